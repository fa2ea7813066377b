import json
import math
import subprocess
import sys

import numpy as np
import pytest

from cmmsd.analysis import overshoot, settling_time
from cmmsd.io import atomic_path, write_results, write_text


def test_settling_time_interpolates_the_last_exit():
    t = np.arange(6) * 0.1
    x = np.array([0.0, 0.5, 1.3, 0.9, 1.05, 1.0])
    # last sample outside |x - 1| <= 0.1 is t = 0.3 (0.9 is on the edge: inside)
    assert settling_time(t, x, 1.0, 0.1) == pytest.approx(0.2 + 0.1 * (0.3 - 0.1) / (0.3 - 0.1))
    assert settling_time(t, x, 1.0, 0.5) == pytest.approx(0.0 + 0.1 * (1.0 - 0.5) / 0.5)
    assert settling_time(t, np.full(6, 1.0), 1.0, 0.1) == 0.0
    assert math.isinf(settling_time(t, np.zeros(6), 1.0, 0.1))


def test_overshoot_is_directional():
    assert overshoot(np.array([0.0, 1.2, 1.0]), 0.0, 1.0) == pytest.approx(0.2)
    assert overshoot(np.array([0.0, -1.1, -1.0]), 0.0, -1.0) == pytest.approx(0.1)
    assert overshoot(np.array([0.0, 0.9]), 0.0, 1.0) == 0.0


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path):
    target = tmp_path / "results.json"
    write_text(target, "old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as temporary:
            temporary.write_text("half of the new")
            raise RuntimeError("crash mid-write")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]


def test_results_json_has_no_inf_or_nan(tmp_path):
    write_results(tmp_path / "r.json", {"a": math.inf, "b": [1.0, math.nan], "c": {"d": 2.0}})
    written = json.loads((tmp_path / "r.json").read_text())
    assert written.pop("software")["cmmsd"]  # the versions that computed it
    assert written == {"a": None, "b": [1.0, None], "c": {"d": 2.0}}


def test_importing_cmmsd_loads_no_plotting_or_io_libraries():
    code = ("import sys, cmmsd, cmmsd.learning, cmmsd.experiments; "
            "print(sorted(m for m in ('matplotlib', 'h5py', 'dask', 'distributed', 'pyarrow', 'rich')"
            " if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def _loaded_after(code: str) -> set[str]:
    program = f"import sys, json\n{code}\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True,
                         check=True)
    return set(json.loads(out.stdout.splitlines()[-1]))


# what a simulation does not call, or not at import (issue 24, item 1): the spectral
# analysis and its scipy.signal/scipy.stats, the optimisers (margins, minimum-time moves,
# EI humps), the map interpolator, scipy.linalg (imported where the first table or mode
# is computed), every edge (formats, figures, console), the calibration
NOT_FOR_A_SIMULATION = ("scipy.signal", "scipy.stats", "scipy.optimize", "scipy.interpolate",
                        "scipy.linalg",  # the tables' expm, the modes' eigh: on first call
                        "matplotlib", "h5py", "rich", "cmmsd.io", "cmmsd.plotting",
                        "cmmsd.analysis.modes", "cmmsd.analysis.resonance",
                        "cmmsd.calibration", "cmmsd.experiments", "cmmsd.sessions")


def test_from_cmmsd_import_simulate_loads_only_what_a_simulation_calls():
    loaded = _loaded_after("from cmmsd import simulate")
    assert "cmmsd.sim.simulate" in loaded and "numba" in loaded  # the check can see
    assert sorted(m for m in loaded if m.startswith(NOT_FOR_A_SIMULATION)) == []


def test_import_cmmsd_loads_no_numerical_library():
    loaded = _loaded_after("import cmmsd")
    assert "cmmsd" in loaded
    assert sorted(m for m in loaded if m.split(".")[0] in ("numpy", "scipy", "numba")) == []


def test_the_lazy_analysis_names_resolve_and_unknown_ones_are_refused():
    import cmmsd.analysis as analysis

    assert analysis.identify_modes.__module__ == "cmmsd.analysis.modes"
    assert set(analysis.__all__) <= set(dir(analysis))
    with pytest.raises(AttributeError, match="no_such_name"):
        analysis.no_such_name  # noqa: B018


@pytest.mark.parametrize("value, expected", [("true", True), ("1", True), ("yes", True),
                                             ("", False), ("0", False), ("false", False),
                                             ("False", False), ("no", False), ("off", False)])
def test_ci_false_is_not_ci(monkeypatch, value, expected):
    from ..shared_data import under_ci

    monkeypatch.setenv("CI", value)
    assert under_ci() is expected
