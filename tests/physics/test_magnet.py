"""The dipole force law against closed forms and the dipole energy, and the force-balance predictions."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lurebot_sim.physics import magnet

MU0 = 4e-7 * math.pi


def test_coaxial_pull_matches_closed_form():
    # Two coaxial dipoles: F = 3 μ0 m1 m2 / (2 π h⁴), attractive (docs/facts.md, "Costs": 0.38 N at 10 mm, 0.08 A m²).
    f = magnet.dipole_force(0.08, 0.08, [0.0, 0.0, 0.010])
    assert f[0] == 0 and f[1] == 0
    assert f[2] == pytest.approx(-3 * MU0 * 0.08**2 / (2 * math.pi * 0.010**4), rel=1e-8)
    assert f[2] == pytest.approx(-0.384, abs=1e-3)
    assert magnet.hold_down_force(0.08, 0.08, 0.010) == pytest.approx(-f[2], rel=1e-12)


def test_force_is_minus_gradient_of_dipole_energy():
    # U = -m2·B1, B1 = μ0/(4π) (3 (m1·r̂) r̂ - m1) / r³; both moments along z.
    m1, m2 = 0.3, 0.05

    def energy(r):
        r = np.asarray(r, float)
        d = np.linalg.norm(r)
        bz = MU0 / (4 * math.pi) * m1 * (3 * (r[2] / d) ** 2 - 1) / d**3
        return -m2 * bz

    rng = np.random.default_rng(3)
    for _ in range(20):
        r = np.array([*rng.uniform(-0.03, 0.03, 2), rng.uniform(0.005, 0.03)])
        h = 1e-7
        grad = np.array([(energy(r + h * e) - energy(r - h * e)) / (2 * h) for e in np.eye(3)])
        np.testing.assert_allclose(magnet.dipole_force(m1, m2, r), -grad, rtol=1e-5, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.floats(-0.05, 0.05), st.floats(-0.05, 0.05), st.floats(0.002, 0.05))
def test_the_law_is_the_closed_form_dipole_force(dx, dy, dz):
    """The compiled law (the one the substeps call) against F = C [x (1 - 5z²/r²), y (1 - 5z²/r²),
    z (3 - 5z²/r²)], C = 3 μ0 m_r m_l / (4 π r⁵), evaluated here on its own."""
    m_r, m_l = 0.375, 0.02
    r2 = dx * dx + dy * dy + dz * dz
    c = 3 * magnet.MU0_OVER_4PI * m_r * m_l / r2 ** 2.5  # mu0 / 4 pi of the 2019 SI
    q = 5 * dz * dz / r2
    expected = np.array([c * dx * (1 - q), c * dy * (1 - q), c * dz * (3 - q)])
    got = magnet.dipole_law(magnet.coupling_constant(m_r, m_l), dx, dy, dz)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12 * float(np.linalg.norm(expected)))
    np.testing.assert_array_equal(magnet.dipole_force(m_r, m_l, [dx, dy, dz]), got)  # the same law on arrays


def test_lateral_force_shape():
    h = 0.02
    rho = np.linspace(1e-5, 3 * h, 30001)
    f = magnet.lateral_force(0.375, 0.02, h, rho)
    # rises linearly with stiffness 2 F0 / h ...
    f0 = magnet.hold_down_force(0.375, 0.02, h)
    assert f[0] / rho[0] == pytest.approx(2 * f0 / h, rel=1e-4)
    # ... peaks at 0.389 h ...
    assert rho[np.argmax(f)] == pytest.approx(0.3892 * h, rel=2e-3)
    assert magnet.hold_peak_offset(h) == pytest.approx(rho[np.argmax(f)], rel=2e-3)
    # ... and turns repulsive beyond 2 h
    assert np.all(f[rho < 2 * h - 1e-6] > 0) and np.all(f[rho > 2 * h + 1e-6] < 0)
    # the pull toward the floor vanishes at ρ = h √(2/3)
    n = magnet.normal_force(0.375, 0.02, h, rho)
    assert rho[np.argmax(n <= 0)] == pytest.approx(h * math.sqrt(2 / 3), rel=1e-3)


def test_steady_lag_frictionless_is_zero_and_small_friction_is_mu_h_over_2():
    assert magnet.steady_lag(0.375, 0.02, 0.02, 0.0) == 0.0
    # small offsets: F_lat / F_z = 2 ρ / h, so μ N = F_lat gives ρ ≈ μ h / 2
    assert magnet.steady_lag(0.375, 0.02, 0.02, 0.01) == pytest.approx(0.01 * 0.02 / 2, rel=2e-3)


def test_breakaway_predictions_are_ordered_and_scale_with_mass():
    args = (0.375, 0.02, 0.02, 0.15)
    a_qs, rho = magnet.breakaway_acceleration(*args, 0.002, 0.005)
    a_step = magnet.step_breakaway_acceleration(*args, 0.002, 0.005)
    assert 0 < a_step < a_qs
    assert rho > magnet.hold_peak_offset(0.02)  # friction falls with offset, so the hold peaks later
    a_qs2, _ = magnet.breakaway_acceleration(*args, 0.004, 0.005)
    assert a_qs2 == pytest.approx(a_qs / 2, rel=1e-9)


def test_cannot_hold_raises():
    with pytest.raises(ValueError, match="cannot hold"):
        magnet.steady_lag(0.375, 0.02, 0.02, 0.15, drag=1.0)


@pytest.mark.parametrize("gap", [0.0, -0.01, float("nan")])
def test_bad_gap_is_named(gap):
    with pytest.raises(ValueError, match="gap"):
        magnet.hold_down_force(0.1, 0.1, gap)
