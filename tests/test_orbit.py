"""Two-body + J2 gravity, ECI<->Hill frames, elements and RK4 against independent references."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _orbit_ref import J2, MU, RE, gravity_np, hill_axes, hill_from_matrix, kepler_state

from jaxsat import constants
from jaxsat.dynamics import cw as cw_mod
from jaxsat.dynamics import eci_to_hill, elements_to_eci, gravity_j2, hill_to_eci
from jaxsat.dynamics import orbit as orbit_mod


def _random_positions(rng, n):
    """Points from 6500 to 42,000 km radius at every latitude (poles included)."""
    r = rng.uniform(6.5e6, 4.2e7, n)
    lat = np.concatenate([rng.uniform(-np.pi / 2, np.pi / 2, n - 2), [np.pi / 2, -np.pi / 2]])
    lon = rng.uniform(-np.pi, np.pi, n)
    return np.stack(
        [r * np.cos(lat) * np.cos(lon), r * np.cos(lat) * np.sin(lon), r * np.sin(lat)], axis=-1
    )


def test_earth_constants_match_egm96_and_the_500km_orbit():
    """jaxsat.constants against the independent reference values and published figures."""
    assert (constants.MU_EARTH, constants.R_EARTH, constants.J2_EARTH) == (MU, RE, J2)
    # EGM96 normalized C20 = -4.84165371736e-4 (Lemoine et al. 1998): J2 = -sqrt(5) C20
    assert constants.J2_EARTH == pytest.approx(-np.sqrt(5.0) * -4.84165371736e-4, rel=1e-7)
    # a 500 km circular orbit has a period of 94.62 min
    assert 2 * np.pi / constants.N_DEFAULT == pytest.approx(94.62 * 60.0, abs=1.0)
    assert constants.N_DEFAULT == np.sqrt(MU / (RE + 500e3) ** 3)
    # the dynamics modules re-export the same values (kept importable from there)
    assert orbit_mod.MU_EARTH is constants.MU_EARTH and cw_mod.MU_EARTH is constants.MU_EARTH


def test_gravity_matches_numpy_formula():
    r = _random_positions(np.random.default_rng(0), 2000)
    got = np.asarray(gravity_j2(r))
    ref = gravity_np(r)
    rel = np.linalg.norm(got - ref, axis=-1) / np.linalg.norm(ref, axis=-1)
    assert got.shape == (2000, 3) and got.dtype == np.float64
    assert rel.max() <= 1e-12


def test_gravity_is_minus_gradient_of_j2_potential():
    """a = -grad V, V = -mu/r + mu J2 R^2 (3 z^2/r^2 - 1)/(2 r^3), gradient by jax.grad."""

    def V(r):
        rn = jnp.sqrt(jnp.sum(r * r))
        return -MU / rn + MU * orbit_mod.J2_EARTH * RE**2 * (3 * (r[2] / rn) ** 2 - 1) / (2 * rn**3)

    r = _random_positions(np.random.default_rng(1), 500)
    ref = -np.asarray(jax.vmap(jax.grad(V))(jnp.asarray(r)))
    got = np.asarray(gravity_j2(r))
    rel = np.linalg.norm(got - ref, axis=-1) / np.linalg.norm(ref, axis=-1)
    assert rel.max() <= 1e-12
    # The J2 part alone (size ~1e-3 of the total) is resolved too, not hidden in the total.
    pert = got - np.asarray(gravity_j2(r, j2=0.0))
    pert_ref = ref + MU * r / np.linalg.norm(r, axis=-1, keepdims=True) ** 3
    assert (
        np.max(np.linalg.norm(pert - pert_ref, axis=-1) / np.linalg.norm(pert_ref, axis=-1)) < 1e-8
    )


def test_gravity_shapes_and_jit():
    r = _random_positions(np.random.default_rng(2), 12).reshape(3, 4, 3)
    out = jax.jit(gravity_j2)(r)
    assert out.shape == (3, 4, 3)
    np.testing.assert_allclose(out, gravity_np(r), rtol=1e-12)


ECCS = [0.0, 0.01, 0.05, 0.1]


def _elements(rng, e):
    return dict(
        a=rng.uniform(6.9e6, 7.5e6),
        e=e,
        inc=rng.uniform(0.0, np.pi),
        raan=rng.uniform(-np.pi, np.pi),
        argp=rng.uniform(-np.pi, np.pi),
        nu=rng.uniform(-np.pi, np.pi),
    )


@pytest.mark.parametrize("e", ECCS)
def test_elements_to_eci_matches_perifocal_rotation(e):
    rng = np.random.default_rng(10)
    for _ in range(10):
        el = _elements(rng, e)
        ref, _, _ = kepler_state(**el)
        got = np.asarray(elements_to_eci(**el))
        assert np.max(np.abs(got[:3] - ref[:3])) < 1e-8
        assert np.max(np.abs(got[3:] - ref[3:])) < 1e-11
        # vis-viva and |h| = sqrt(mu p): independent of any rotation convention
        r, v = np.linalg.norm(got[:3]), np.linalg.norm(got[3:])
        assert abs((v * v / 2 - MU / r) / (-MU / (2 * el["a"])) - 1) < 1e-13
        h = np.linalg.norm(np.cross(got[:3], got[3:]))
        assert abs(h / np.sqrt(MU * el["a"] * (1 - e * e)) - 1) < 1e-13
        assert abs(np.arccos(np.cross(got[:3], got[3:])[2] / h) - el["inc"]) < 1e-9


@pytest.mark.parametrize("e", ECCS)
def test_eci_to_hill_matches_independent_frames(e):
    """Two references: the Keplerian frame from elements, and Gram-Schmidt on (r0, v0)."""
    rng = np.random.default_rng(20)
    for _ in range(8):
        el = _elements(rng, e)
        chief, C_kep, om_kep = kepler_state(**el)
        deputies = chief + np.concatenate(
            [rng.normal(0, 2e3, (16, 3)), rng.normal(0, 2.0, (16, 3))], axis=-1
        )
        got = np.asarray(eci_to_hill(chief, deputies))
        for C, om in ((C_kep, om_kep), hill_axes(chief)):
            ref = hill_from_matrix(chief, C, om, deputies)
            assert np.max(np.abs(got[:, :3] - ref[:, :3])) < 1e-8
            assert np.max(np.abs(got[:, 3:] - ref[:, 3:])) < 1e-11
        # axis convention: a deputy straight above the chief is +x, ahead along v_t is +y
        up = np.concatenate([chief[:3] * (1 + 100.0 / np.linalg.norm(chief[:3])), chief[3:]])
        h_up = np.asarray(eci_to_hill(chief, up))
        np.testing.assert_allclose(h_up[:3], [100.0, 0.0, 0.0], atol=1e-8)


@pytest.mark.parametrize("e", ECCS)
def test_hill_eci_round_trip(e):
    """Offsets (the plant's representation): <= 1e-9 m and <= 1e-12 m/s. Absolute ECI states:
    <= 1e-9 m, and velocity at the float64 limit of storing r (~7e6 m) and v (~8e3 m/s):
    |dv_err| <= |ulp(v)| + |omega| |ulp(r)| (norms over 3 components), ~2.5e-12 m/s."""
    rng = np.random.default_rng(30)
    for _ in range(8):
        chief, _, _ = kepler_state(**_elements(rng, e))
        hill = np.concatenate([rng.uniform(-5e3, 5e3, (64, 3)), rng.uniform(-5, 5, (64, 3))], -1)
        back = np.asarray(orbit_mod.eci_rel_to_hill(chief, orbit_mod.hill_to_eci_rel(chief, hill)))
        assert np.max(np.linalg.norm(back[:, :3] - hill[:, :3], axis=-1)) <= 1e-9
        assert np.max(np.linalg.norm(back[:, 3:] - hill[:, 3:], axis=-1)) <= 1e-12

        eci = np.asarray(hill_to_eci(chief, hill))
        back = np.asarray(eci_to_hill(chief, eci))
        assert np.max(np.linalg.norm(back[:, :3] - hill[:, :3], axis=-1)) <= 1e-9
        om = np.linalg.norm(np.cross(chief[:3], chief[3:])) / np.sum(chief[:3] ** 2)
        ulp = lambda a: np.linalg.norm(np.spacing(np.abs(a)), axis=-1)
        bound = ulp(eci[:, 3:]) + om * ulp(eci[:, :3])
        assert np.all(np.linalg.norm(back[:, 3:] - hill[:, 3:], axis=-1) <= bound)

        eci = chief + np.concatenate([rng.normal(0, 2e3, (64, 3)), rng.normal(0, 2, (64, 3))], -1)
        back = np.asarray(hill_to_eci(chief, eci_to_hill(chief, eci)))
        assert np.max(np.linalg.norm(back[:, :3] - eci[:, :3], axis=-1)) <= 1e-9
        assert np.all(np.linalg.norm(back[:, 3:] - eci[:, 3:], axis=-1) <= ulp(eci[:, 3:]))


def test_hill_of_chief_is_zero_and_shapes():
    chief, _, _ = kepler_state(7e6, 0.05, 1.0, 0.3, 0.2, 0.1)
    assert np.all(np.abs(np.asarray(eci_to_hill(chief, chief))) < 1e-12)
    out = jax.jit(eci_to_hill)(chief, np.tile(chief, (2, 3, 1)))
    assert out.shape == (2, 3, 6)


def test_rk4_is_fourth_order():
    """Harmonic oscillator: halving h cuts the global error by 2^4."""
    f = lambda y: (y[1], -y[0])
    errs = []
    for n in (50, 100):
        h = 2.0 / n
        y = (jnp.float64(1.0), jnp.float64(0.0))
        y = jax.lax.fori_loop(0, n, lambda i, y, h=h: orbit_mod.rk4_step(f, y, h), y)
        errs.append(abs(float(y[0]) - np.cos(2.0)))
    assert 14.0 < errs[0] / errs[1] < 18.0
