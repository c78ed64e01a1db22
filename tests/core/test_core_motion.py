"""Target motion models: stationary, and the eq. 19 wind drift kernel and truth sampling."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, stats
from strategies import wind_drifts

from sarplanner.core import StationaryMotion, WindDriftMotion

cells = st.floats(2.0, 100.0)
dts = st.floats(0.1, 5.0)


def kernel_moments(k: np.ndarray, cell_m: float):
    """Mean (east, north) and second moments of a centred displacement kernel, in metres."""
    r = k.shape[0] // 2
    off = np.arange(-r, r + 1) * cell_m
    me, mn = k.sum(axis=0) @ off, k.sum(axis=1) @ off
    return (me, mn), (k.sum(axis=0) @ off**2, k.sum(axis=1) @ off**2)


def test_stationary_motion_is_the_identity():
    m = StationaryMotion()
    assert m.kernel(10.0, 1.0) is None
    assert m.mean_displacement_m(3.0) == (0.0, 0.0)
    assert m.sample_displacement_m(np.random.default_rng(0), 3.0) == (0.0, 0.0)


def test_paper_parameters_and_mean_speed():
    m = WindDriftMotion()
    assert (m.a, m.b, m.v_max_m_s, m.sigma_direction_rad) == (4.0, 5.0, 60.0, math.pi / 4)
    # Beta(4, 5) mean is 4/9: mean speed 60 * 4 / 9 = 26.67 m/s. Drifting east (mu = 0) with
    # theta ~ N(0, (pi/4)^2) truncated at +-pi: E[cos theta] from a direct integral.
    s, half = math.pi / 4, math.pi
    num = integrate.quad(lambda t: math.cos(t) * math.exp(-0.5 * (t / s) ** 2), -half, half)[0]
    den = integrate.quad(lambda t: math.exp(-0.5 * (t / s) ** 2), -half, half)[0]
    me, mn = m.mean_displacement_m(1.0)
    assert me == pytest.approx(60.0 * 4 / 9 * num / den, rel=1e-10)
    assert mn == pytest.approx(0.0, abs=1e-12)
    # untruncated E[cos] = exp(-s^2/2); truncation at 4 sigma changes it by < 1e-4
    assert num / den == pytest.approx(math.exp(-s * s / 2), rel=1e-3)


@settings(max_examples=50, deadline=None)
@given(st.floats(1.0, 8.0), st.floats(1.0, 8.0), st.floats(0.05, 3.0), st.floats(-math.pi, math.pi),
       st.floats(0.0, 1.0), dts)
def test_analytic_mean_matches_direct_integration(a, b, sigma, mu, factor, dt):
    m = WindDriftMotion(a=a, b=b, v_max_m_s=30.0, mean_direction_rad=mu, sigma_direction_rad=sigma,
                        drift_factor=factor)
    half = min(4 * sigma, math.pi)
    weight = stats.norm(0.0, sigma)
    den = weight.cdf(half) - weight.cdf(-half)
    ecos = integrate.quad(lambda t: math.cos(t) * weight.pdf(t), -half, half)[0] / den
    speed = factor * dt * 30.0 * a / (a + b)
    me, mn = m.mean_displacement_m(dt)
    assert me == pytest.approx(speed * ecos * math.cos(mu), abs=1e-9 * (1 + speed))
    assert mn == pytest.approx(speed * ecos * math.sin(mu), abs=1e-9 * (1 + speed))


@settings(max_examples=50, deadline=None)
@given(wind_drifts(), cells, dts)
def test_kernel_is_a_centred_probability_mass(motion, cell, dt):
    k = motion.kernel(cell, dt)
    assert k.ndim == 2 and k.shape[0] == k.shape[1] and k.shape[0] % 2 == 1
    assert (k >= 0).all()
    assert k.sum() == pytest.approx(1.0, abs=1e-12)
    # no mass beyond the largest possible drift (plus the one cell the bilinear deposit spreads)
    r = k.shape[0] // 2
    reach = motion.drift_factor * motion.v_max_m_s * dt / cell + 1.0
    jj, ii = np.mgrid[-r:r + 1, -r:r + 1]
    assert k[np.hypot(ii, jj) > reach * math.sqrt(2) + 1e-9].sum() == 0.0


@settings(max_examples=50, deadline=None)
@given(st.floats(1.0, 8.0), st.floats(1.0, 8.0), st.floats(0.05, 3.0), st.floats(-math.pi, math.pi),
       st.floats(0.1, 1.0), cells, dts)
def test_kernel_mean_displacement_matches_the_analytic_mean(a, b, sigma, mu, factor, cell, dt):
    m = WindDriftMotion(a=a, b=b, v_max_m_s=30.0, mean_direction_rad=mu, sigma_direction_rad=sigma,
                        drift_factor=factor)
    (me, mn), _ = kernel_moments(m.kernel(cell, dt), cell)
    ae, an = m.mean_displacement_m(dt)
    scale = factor * 30.0 * dt  # the largest drift in one step
    # bilinear deposition keeps the quadrature mean exactly; the midpoint rule (48 x 48 nodes)
    # is within ~1e-3 of the largest drift of the exact mean
    assert me == pytest.approx(ae, abs=2e-3 * scale)
    assert mn == pytest.approx(an, abs=2e-3 * scale)


@pytest.mark.parametrize("kwargs", [
    dict(),  # the paper's model drifting east
    dict(mean_direction_rad=2.5, sigma_direction_rad=0.3, drift_factor=0.05),  # a life raft, leeway 5 %
    dict(a=2.0, b=2.0, v_max_m_s=10.0, mean_direction_rad=-1.0, sigma_direction_rad=1.0),
])
def test_monte_carlo_truth_samples_match_the_kernel(kwargs):
    m = WindDriftMotion(**kwargs)
    dt, cell, n = 1.0, 5.0, 6000
    rng = np.random.default_rng(12345)
    s = np.array([m.sample_displacement_m(rng, dt) for _ in range(n)])
    mean, std = s.mean(axis=0), s.std(axis=0)
    ae, an = m.mean_displacement_m(dt)
    se = std / math.sqrt(n)
    assert abs(mean[0] - ae) < 5 * se[0] + 1e-12
    assert abs(mean[1] - an) < 5 * se[1] + 1e-12
    # never further than the largest drift
    assert (np.hypot(s[:, 0], s[:, 1]) <= m.drift_factor * m.v_max_m_s * dt * (1 + 1e-12)).all()
    # second moments: the kernel adds at most a quarter cell^2 (bilinear spreading) per axis
    (ke, kn), (k2e, k2n) = kernel_moments(m.kernel(cell, dt), cell)
    assert ke == pytest.approx(ae, abs=2e-3 * m.drift_factor * m.v_max_m_s * dt)
    assert kn == pytest.approx(an, abs=2e-3 * m.drift_factor * m.v_max_m_s * dt)
    mc2 = (s**2).mean(axis=0)
    tol = 6 * (s**2).std(axis=0) / math.sqrt(n)
    assert mc2[0] - tol[0] <= k2e <= mc2[0] + cell**2 / 4 + tol[0]
    assert mc2[1] - tol[1] <= k2n <= mc2[1] + cell**2 / 4 + tol[1]


def test_zero_drift_factor_gives_the_identity_kernel():
    k = WindDriftMotion(drift_factor=0.0).kernel(10.0, 1.0)
    assert k.shape == (3, 3)
    expected = np.zeros((3, 3))
    expected[1, 1] = 1.0
    np.testing.assert_array_equal(k, expected)


def test_kernel_orientation_east_and_north():
    # kernel[R + j, R + i] is the probability of moving i cells east and j cells north
    east = WindDriftMotion(mean_direction_rad=0.0, sigma_direction_rad=0.1, v_max_m_s=20.0)
    k = east.kernel(2.0, 1.0)  # mean drift 8.9 m = 4.4 cells
    (me, mn), _ = kernel_moments(k, 2.0)
    assert me > 5.0 and abs(mn) < 1e-9
    r = k.shape[0] // 2
    assert k[:, r + 1:].sum() > 0.9  # mass is east of the centre column
    north = WindDriftMotion(mean_direction_rad=math.pi / 2, sigma_direction_rad=0.1, v_max_m_s=20.0)
    kn = north.kernel(2.0, 1.0)
    assert kn[r + 1:, :].sum() > 0.9  # rows increase northward
    # rotating the drift by 90 degrees CCW rotates the kernel: (i, j) -> (-j, i)
    np.testing.assert_allclose(kn, np.rot90(k, -1), atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(wind_drifts(), cells, dts, st.floats(0.25, 4.0))
def test_kernel_depends_only_on_drift_in_cells(motion, cell, dt, scale):
    # the same drift in cells (dt * scale with cells * scale) gives the same kernel
    k1 = motion.kernel(cell, dt)
    k2 = motion.kernel(cell * scale, dt * scale)
    if k1.shape == k2.shape:  # the support radius may round differently by a cell
        np.testing.assert_allclose(k1, k2, atol=1e-9)
    else:
        (m1, _), (m2, _) = kernel_moments(k1, cell), kernel_moments(k2, cell)
        np.testing.assert_allclose(m1, m2, atol=1e-9 * cell)


@pytest.mark.parametrize("kwargs", [dict(a=0.0), dict(b=-1.0), dict(v_max_m_s=0.0),
                                    dict(sigma_direction_rad=0.0), dict(drift_factor=-0.1)])
def test_invalid_parameters(kwargs):
    with pytest.raises(ValueError):
        WindDriftMotion(**kwargs)
