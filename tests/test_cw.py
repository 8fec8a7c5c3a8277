"""CW discretization against scipy's matrix exponential of the augmented system."""

import numpy as np
import pytest
import scipy.linalg

from jaxsat.dynamics import cw_discretize, cw_drift, cw_matrices


def _reference(n, dt, m):
    A = np.zeros((6, 6))
    A[0:3, 3:6] = np.eye(3)
    A[3, 0], A[3, 4], A[4, 3], A[5, 2] = 3 * n * n, 2 * n, -2 * n, -n * n
    B = np.vstack([np.zeros((3, 3)), np.eye(3) / m])
    M = np.zeros((9, 9))
    M[:6, :6], M[:6, 6:] = A * dt, B * dt
    E = scipy.linalg.expm(M)
    return E[:6, :6], E[:6, 6:]


@pytest.mark.parametrize("mass", [1.0, 12.5])
def test_cw_discretize_matches_expm(mass):
    worst = 0.0
    for n in np.geomspace(1e-4, 2e-3, 9):
        for dt in np.geomspace(0.1, 10.0, 9):
            Phi, Gamma = cw_discretize(n, dt, mass)
            P_ref, G_ref = _reference(n, dt, mass)
            for got, ref in ((Phi, P_ref), (Gamma, G_ref)):
                nz = ref != 0
                assert np.all(got[~nz] == 0)
                worst = max(worst, np.max(np.abs(got[nz] - ref[nz]) / np.abs(ref[nz])))
    assert worst <= 1e-12, worst


def test_cw_discretize_float64_and_shapes():
    Phi, Gamma = cw_discretize(1.1e-3, 1.0, 1.0)
    assert Phi.shape == (6, 6) and Gamma.shape == (6, 3)
    assert Phi.dtype == np.float64 and Gamma.dtype == np.float64


def test_cw_drift_is_A_times_state():
    n = 1.3e-3
    A, _ = cw_matrices(n, 1.0)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(5, 6)) * [100, 100, 100, 1, 1, 1]
    np.testing.assert_allclose(np.asarray(cw_drift(x, n)), x @ A[3:].T, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize(
    "kw,field",
    [
        ({"n": 0.0}, "n"),
        ({"n": -1e-3}, "n"),
        ({"dt": 0.0}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"mass": -1.0}, "mass"),
        ({"mass": float("inf")}, "mass"),
    ],
)
def test_cw_discretize_rejects_bad_input(kw, field):
    args = {"n": 1e-3, "dt": 1.0, "mass": 1.0} | kw
    with pytest.raises(ValueError, match=field):
        cw_discretize(**args)
