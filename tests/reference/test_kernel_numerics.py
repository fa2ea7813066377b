"""The compiled kernel's own numerics against scipy: the matrix exponential, the map
interpolation and the plant matrices."""

import numpy as np
import pytest
import scipy.interpolate
import scipy.linalg

from cmmsd import Chain, ParameterMap
from cmmsd.sim import kernels


# Norms up to 40 need a few squarings; at 500 (entries near 1e182) the exponential
# itself is conditioned to about 1e-11, which bounds any algorithm.
@pytest.mark.parametrize("scale, rtol", [(1e-3, 1e-12), (0.3, 1e-12), (2.0, 1e-12),
                                         (40.0, 1e-11), (500.0, 1e-10)])
def test_expm_matches_scipy(scale, rtol):
    rng = np.random.default_rng(int(scale * 1000))
    for size in (2, 5, 9):
        matrix = rng.normal(size=(size, size)) * scale / size
        expected = scipy.linalg.expm(matrix)
        np.testing.assert_allclose(kernels.expm(matrix), expected, rtol=rtol,
                                   atol=1e-13 * np.abs(expected).max())


@pytest.mark.slow  # compiling the oracle (numba's np.linalg.solve) takes 5-7 s
def test_expm_solve_is_numba_np_linalg_solve_bit_for_bit():
    """The Pade quotient's direct LAPACK call (cmmsd.model.exponential._solve) gives the
    bits numba's np.linalg.solve gives (the same dgesv on the same column-major copies),
    on well- and ill-conditioned systems of the sizes the package meets."""
    import numba

    from cmmsd.model import exponential

    @numba.njit
    def numba_solve(a, b):
        return np.ascontiguousarray(np.linalg.solve(a, b))

    rng = np.random.default_rng(5)
    for size in (1, 2, 4, 5, 7, 12):
        for conditioning in (1.0, 1e-6, 1e-12):
            a = rng.normal(size=(size, size))
            a[:, 0] = a[:, -1] + conditioning * a[:, 0]  # near-dependent columns
            a += np.eye(size) * (size == 1)
            b = rng.normal(size=(size, size))
            assert np.array_equal(exponential._solve(a, b), numba_solve(a, b))
    with pytest.raises(ZeroDivisionError):
        exponential._solve(np.zeros((3, 3)), np.eye(3))


def test_expm_of_a_chain_step_matches_scipy():
    chain = Chain((200.0, 40.0, 10.0), (0.95e5, 3e4), (80.0, 5.0))
    a, b = chain.state_space()
    augmented = np.zeros((7, 7))
    augmented[:6, :6] = a * 1e-3
    augmented[:6, 6:] = b * 1e-3
    np.testing.assert_allclose(kernels.expm(augmented), scipy.linalg.expm(augmented),
                               rtol=1e-12, atol=1e-16)


@pytest.mark.parametrize("shape", [(5,), (4, 3), (3, 1, 4), (1,)])
def test_map_interpolation_matches_regular_grid_interpolator(shape):
    rng = np.random.default_rng(len(shape))
    grid = tuple(np.sort(rng.uniform(-1, 2, size=s)) if s > 1 else np.array([0.3])
                 for s in shape)
    n = 3
    masses = rng.uniform(1, 10, size=(*shape, n))
    stiffnesses = rng.uniform(1e3, 1e4, size=(*shape, n - 1))
    dampings = rng.uniform(0, 5, size=(*shape, n - 1))
    names = tuple("xyz"[: len(shape)])
    parameter_map = ParameterMap(names, grid, masses, stiffnesses, dampings)
    offsets = np.concatenate(([0], np.cumsum(shape))).astype(np.int64)
    nodes = np.concatenate(grid)
    values = parameter_map.flat_parameters()
    for _ in range(50):
        point = np.array([rng.uniform(g[0], g[-1]) if g.size > 1 else g[0] for g in grid])
        out = np.empty(values.shape[1])
        assert kernels.interpolate(nodes, offsets, values, point, out) == -1
        np.testing.assert_allclose(out, parameter_map.parameters_at(point), rtol=1e-12)
        # and against scipy directly on the active axes
        active = [d for d, s in enumerate(shape) if s > 1]
        if active:
            table = np.concatenate((masses, stiffnesses, dampings), axis=-1)
            table = table.reshape(*[shape[d] for d in active], -1)
            reference = scipy.interpolate.RegularGridInterpolator(
                tuple(grid[d] for d in active), table)(point[active])[0]
            np.testing.assert_allclose(out, reference, rtol=1e-12)
    if any(s > 1 for s in shape):
        d = next(d for d, s in enumerate(shape) if s > 1)
        outside = np.array([g[0] for g in grid])
        outside[d] = grid[d][-1] + 0.01
        assert kernels.interpolate(nodes, offsets, values, outside, np.empty(values.shape[1])) == d


def test_plant_matrices_match_the_chain_state_space():
    chain = Chain((200.0, 40.0, 10.0), (0.95e5, 3e4), (80.0, 5.0))
    a = np.zeros((2, 6, 6))
    g = np.zeros((2, 6, 4))
    kernels.build_continuous(np.array(chain.masses), np.array(chain.stiffnesses),
                             np.array(chain.dampings), 0.0, 0.0, np.inf, a, g)
    a_ref, b_ref = chain.state_space()
    np.testing.assert_allclose(a[0], a_ref, rtol=1e-15)
    np.testing.assert_allclose(g[0][:, 0], b_ref[:, 0], rtol=1e-15)  # the force command
    np.testing.assert_allclose(g[0][:, 1], b_ref[:, 0], rtol=1e-15)  # the friction input
    assert np.all(a[1][[0, 3]] == 0) and np.all(g[1][[0, 3]] == 0)  # stuck: mass 1 clamped
