"""Figures; the only package that imports matplotlib."""

from .figures import (save_loop_figures, save_calibration_figure, save_pareto_figure, save_verification_figure, save_robustness_figure, save_convergence_figure, plot_spectrum, save_spectrum_figure, plot_shaper_sensitivity, save_shaper_figure, plot_cascade_load, plot_jerk_and_servo, plot_masses, plot_motor_position,
                      plot_reference, save_reproduction_figures, plot_axis_errors,
                      save_simulation_figures, save_workspace_figure, save_sweep_figure)

__all__ = ["save_loop_figures", "save_calibration_figure", "save_pareto_figure", "save_verification_figure", "save_robustness_figure", "save_convergence_figure", "plot_spectrum", "save_spectrum_figure", "plot_shaper_sensitivity", "save_shaper_figure", "plot_cascade_load", "plot_jerk_and_servo", "plot_masses", "plot_motor_position",
           "plot_reference", "save_reproduction_figures", "plot_axis_errors",
           "save_simulation_figures", "save_workspace_figure", "save_sweep_figure"]
