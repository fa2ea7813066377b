"""The chained mass-spring-damper model of eq. (1).

The paper writes ``M(Q) x'' = K(Q) x + A(Q) x' + B u + eta``, with its K and A carrying
the minus signs. Here the same physics is written with positive semidefinite matrices,
``M x'' = -K x - C x' + B u``: spring ``k_i`` and damper ``c_i`` join mass ``i`` and
``i+1``, both ends of the chain are free, and the motor force ``u`` acts on mass 1.
Summing the rows gives ``sum_i m_i x_i'' = u``: springs and dampers are internal forces,
which is what makes Theorem 1 independent of them.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..errors import ModelError
from ..validation import float_tuple


@checked_fields(ModelError)
@dataclass(frozen=True)
class Chain:
    """N masses in a chain, springs and dampers between neighbours, motor force on mass 1.

    Attributes:
        masses: modal masses ``m_1 .. m_N`` [kg]; mass 1 is the motor side.
        stiffnesses: ``k_1 .. k_{N-1}`` [N/m], spring ``i`` between masses ``i`` and ``i+1``.
        dampings: ``c_1 .. c_{N-1}`` [N s/m], damper ``i`` parallel to spring ``i``.
        hardening: cubic coefficients ``k3_1 .. k3_{N-1}`` [N/m^3] of hardening springs,
            whose force is ``k_i d + k3_i d^3`` for a stretch ``d``; zero by default, as in
            eq. (1), which is linear. A non-zero value makes the simulator integrate with
            sub-steps (see cmmsd.sim).
    """

    masses: tuple[float, ...]
    stiffnesses: tuple[float, ...] = ()
    dampings: tuple[float, ...] = ()
    hardening: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        masses = float_tuple("masses", self.masses, ModelError, min_length=1)
        n_links = len(masses) - 1
        stiffnesses = float_tuple("stiffnesses", self.stiffnesses, ModelError, length=n_links)
        dampings = float_tuple("dampings", self.dampings, ModelError, length=n_links)
        for i, m in enumerate(masses):
            if m <= 0.0:
                raise ModelError(f"masses[{i}]", m, "must be > 0 kg")
        for i, k in enumerate(stiffnesses):
            if k <= 0.0:
                raise ModelError(f"stiffnesses[{i}]", k, "must be > 0 N/m")
        for i, c in enumerate(dampings):
            if c < 0.0:
                raise ModelError(f"dampings[{i}]", c, "must be >= 0 N s/m")
        hardening = ((0.0,) * n_links if self.hardening is None
                     else float_tuple("hardening", self.hardening, ModelError, length=n_links))
        for i, k3 in enumerate(hardening):
            if k3 < 0.0:
                raise ModelError(f"hardening[{i}]", k3, "must be >= 0 N/m^3 (a hardening spring)")
        object.__setattr__(self, "hardening", hardening)
        object.__setattr__(self, "masses", masses)
        object.__setattr__(self, "stiffnesses", stiffnesses)
        object.__setattr__(self, "dampings", dampings)

    @property
    def n_masses(self) -> int:
        return len(self.masses)

    @property
    def is_linear(self) -> bool:
        return not any(self.hardening)

    def to_statespace(self):
        """The linear part as a ``control.StateSpace`` (python-control, optional), state
        ``(x_1..x_N, v_1..v_N)``, input u [N], outputs all positions and velocities."""
        try:
            import control
        except ImportError:  # optional dependency: the extra cmmsd[control]
            from ..errors import MissingDependencyError

            raise MissingDependencyError("Chain.to_statespace()", "control",
                                         "cmmsd[control]") from None
        a, b = self.state_space()
        n = self.n_masses
        names = [f"x{i + 1}" for i in range(n)] + [f"v{i + 1}" for i in range(n)]
        return control.ss(a, b, np.eye(2 * n), np.zeros((2 * n, 1)), inputs=["u"],
                          outputs=names, states=names)

    @property
    def total_mass(self) -> float:
        """Rigid-body mass [kg]: what the motor accelerates at low frequency."""
        return float(sum(self.masses))

    def mass_matrix(self) -> np.ndarray:
        return np.diag(self.masses)

    def stiffness_matrix(self) -> np.ndarray:
        """K of ``M x'' = -K x - C x' + B u`` [N/m] (a path-graph Laplacian)."""
        return _laplacian(self.stiffnesses, self.n_masses)

    def damping_matrix(self) -> np.ndarray:
        """C of ``M x'' = -K x - C x' + B u`` [N s/m]."""
        return _laplacian(self.dampings, self.n_masses)

    def input_vector(self) -> np.ndarray:
        """B of eq. (1): the motor force acts on mass 1 only."""
        b = np.zeros(self.n_masses)
        b[0] = 1.0
        return b

    def state_space(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous ``(A, B)`` for the state ``z = (x_1..x_N, v_1..v_N)`` and input u [N]."""
        n = self.n_masses
        m_inv = 1.0 / np.asarray(self.masses)
        a = np.zeros((2 * n, 2 * n))
        a[:n, n:] = np.eye(n)
        a[n:, :n] = -m_inv[:, None] * self.stiffness_matrix()
        a[n:, n:] = -m_inv[:, None] * self.damping_matrix()
        b = np.zeros((2 * n, 1))
        b[n:, 0] = m_inv * self.input_vector()
        return a, b

    @cached_property
    def _modes(self) -> tuple[np.ndarray, np.ndarray]:
        # Undamped modes: K phi = w^2 M phi, a symmetric-definite generalised problem.
        import scipy.linalg  # here, not at import: issue 24, item 1

        eigenvalues, shapes = scipy.linalg.eigh(self.stiffness_matrix(), self.mass_matrix())
        eigenvalues = np.clip(eigenvalues, 0.0, None)  # the rigid-body mode is 0 up to rounding
        return np.sqrt(eigenvalues), shapes

    def natural_frequencies(self) -> np.ndarray:
        """Undamped natural angular frequencies [rad/s], ascending; the first is the
        rigid-body mode (0)."""
        return self._modes[0].copy()

    def mode_shapes(self) -> np.ndarray:
        """Mass-normalised mode shapes, one column per natural frequency."""
        return self._modes[1].copy()

    def fastest_mode(self) -> float:
        """Highest undamped natural angular frequency [rad/s] (0 for one mass)."""
        return float(self._modes[0][-1])

    def damping_ratios(self) -> np.ndarray:
        """Modal damping ratios of the flexible modes (from the continuous eigenvalues)."""
        a, _ = self.state_space()
        poles = np.linalg.eigvals(a)
        scale = max(1.0, float(np.abs(poles).max()))
        # the rigid-body pair sits at 0; round-off can give it a tiny imaginary part
        flexible = poles[np.abs(poles) > 1e-6 * scale]
        oscillatory = flexible[np.abs(flexible.imag) > 1e-9 * scale]
        upper = oscillatory[oscillatory.imag > 0]
        upper = upper[np.argsort(np.abs(upper))]
        return -upper.real / np.abs(upper)


def _laplacian(values: tuple[float, ...], n: int) -> np.ndarray:
    matrix = np.zeros((n, n))
    for i, value in enumerate(values):
        matrix[i, i] += value
        matrix[i + 1, i + 1] += value
        matrix[i, i + 1] -= value
        matrix[i + 1, i] -= value
    return matrix


@checked(ModelError)
def two_mass_frequency(stiffness: float, load_mass: float, motor_mass: float) -> float:
    """The paper's two-mass natural frequency [rad/s] (Section IV):
    ``omega_m = sqrt(K / M_load) * sqrt(1 + M_load / M_m)``."""
    from ..validation import positive

    k = positive("stiffness", stiffness, ModelError)
    ml = positive("load_mass", load_mass, ModelError)
    mm = positive("motor_mass", motor_mass, ModelError)
    return float(np.sqrt(k / ml) * np.sqrt(1.0 + ml / mm))
