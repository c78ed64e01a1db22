"""The belief: prediction by FFT convolution (eq. 2), Bayes update and evidence (eqs. 3-4, 6)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal
from strategies import beliefs, grids, grids_and_beliefs, poses_on, sensors, wind_drifts

from sarplanner.core import (
    Belief,
    Grid,
    Likelihood,
    Predictor,
    RangeDetectionSensor,
    StationaryMotion,
    WindDriftMotion,
    Window,
    gaussian_prior,
    mixture_prior,
    update,
)

PAPER = RangeDetectionSensor()


def total_mass(b: Belief) -> float:
    return float(b.pdf.sum()) + b.outside_mass


def assert_is_pdf(b: Belief, tol: float = 1e-12):
    assert b.pdf.shape == b.grid.shape
    assert np.isfinite(b.pdf).all()
    assert (b.pdf >= 0).all()
    assert b.outside_mass >= 0
    assert total_mass(b) == pytest.approx(1.0, abs=tol)


def dense_window(grid: Grid) -> Window:
    """A window covering the whole grid (offsets relative to the grid's south-west corner)."""
    return Window(rows=slice(0, grid.ny), cols=slice(0, grid.nx),
                  dx_m=grid.centers_east() - grid.west_m, dy_m=grid.centers_north() - grid.south_m)


def dense(lk: Likelihood, grid: Grid) -> np.ndarray:
    out = np.full(grid.shape, lk.outside)
    out[lk.window.rows, lk.window.cols] = lk.values
    return out


# --- construction ------------------------------------------------------------------------------

def test_from_density_normalises():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=1.0, nx=2, ny=2)
    b = Belief.from_density(g, np.array([[1.0, 2.0], [3.0, 4.0]]))
    np.testing.assert_allclose(b.pdf, [[0.1, 0.2], [0.3, 0.4]], rtol=1e-15)
    assert b.outside_mass == 0.0


@pytest.mark.parametrize("density", [np.zeros((2, 2)), -np.ones((2, 2)), np.ones((3, 2)),
                                     np.array([[1.0, np.nan], [1.0, 1.0]]),
                                     np.array([[1.0, np.inf], [1.0, 1.0]]),
                                     np.array([[2.0, -1.0], [1.0, 1.0]])])
def test_from_density_rejects_non_densities(density):
    g = Grid(west_m=0.0, south_m=0.0, cell_m=1.0, nx=2, ny=2)
    with pytest.raises(ValueError):
        Belief.from_density(g, density)


def test_shape_mismatch_is_rejected():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=1.0, nx=2, ny=3)
    with pytest.raises(ValueError):
        Belief(grid=g, pdf=np.ones((2, 3)) / 6)


def test_entropy_and_mean_hand_computed():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=10.0, nx=4, ny=2)
    uniform = Belief.from_density(g, np.ones(g.shape))
    assert uniform.entropy_nats() == pytest.approx(math.log(8), rel=1e-14)
    assert uniform.mean_m() == (pytest.approx(20.0), pytest.approx(10.0))
    half_off = Belief(grid=g, pdf=uniform.pdf / 2, outside_mass=0.5)
    # 8 cells of 1/16 and one "cell" of 1/2 off the grid
    assert half_off.entropy_nats() == pytest.approx(-(8 / 16 * math.log(1 / 16) + 0.5 * math.log(0.5)))
    point = np.zeros(g.shape)
    point[1, 3] = 1.0
    b = Belief.from_density(g, point)
    assert b.entropy_nats() == 0.0
    assert b.mean_m() == (35.0, 15.0)


def test_gaussian_prior_hand_computed():
    g = Grid.centered(center_east_m=0.0, center_north_m=0.0, width_m=4000.0, height_m=4000.0, cell_m=20.0)
    b = gaussian_prior(g, east_m=100.0, north_m=-300.0, sigma_m=300.0)  # > 5 sigma from the edges
    assert_is_pdf(b)
    e, n = b.mean_m()
    assert e == pytest.approx(100.0, abs=0.5) and n == pytest.approx(-300.0, abs=0.5)
    # ratio between two cells is the ratio of the Gaussian at their centres
    ce, cn = g.centers_east(), g.centers_north()
    i0, j0 = g.cell_of(110.0, -290.0)
    i1, j1 = g.cell_of(610.0, -290.0)
    r = b.pdf[i1, j1] / b.pdf[i0, j0]
    d0 = (ce[j0] - 100.0) ** 2 + (cn[i0] + 300.0) ** 2
    d1 = (ce[j1] - 100.0) ** 2 + (cn[i1] + 300.0) ** 2
    assert r == pytest.approx(math.exp(-(d1 - d0) / (2 * 300.0**2)), rel=1e-12)
    elong = gaussian_prior(g, east_m=0.0, north_m=0.0, sigma_m=200.0, sigma_north_m=600.0)
    ve = elong.pdf.sum(axis=0) @ ce**2
    vn = elong.pdf.sum(axis=1) @ cn**2
    assert math.sqrt(ve) == pytest.approx(200.0, rel=1e-2) and math.sqrt(vn) == pytest.approx(600.0, rel=1e-2)


def test_mixture_prior_weights():
    g = Grid.centered(center_east_m=0.0, center_north_m=0.0, width_m=4000.0, height_m=4000.0, cell_m=20.0)
    b = mixture_prior(g, [(0.75, -1000.0, 0.0, 150.0), (0.25, 1000.0, 0.0, 150.0)])
    assert_is_pdf(b)
    west = b.pdf[:, g.centers_east() < 0].sum()
    assert west == pytest.approx(0.75, abs=1e-9)


# --- prediction (eq. 2) ------------------------------------------------------------------------

def test_stationary_prediction_is_the_identity():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=10.0, nx=5, ny=4)
    b = Belief.from_density(g, np.arange(20.0).reshape(4, 5) + 1)
    p = Predictor(g, StationaryMotion().kernel(g.cell_m, 1.0))
    out = p.predict(b)
    np.testing.assert_array_equal(out.pdf, b.pdf)
    assert out.outside_mass == b.outside_mass


def test_prediction_hand_computed_and_mass_lost_off_the_east_edge():
    # 3 x 3 grid, all mass in the middle of the east column; the kernel moves one cell east
    # with probability 0.5, one cell north with 0.3, and stays with 0.2.
    g = Grid(west_m=0.0, south_m=0.0, cell_m=1.0, nx=3, ny=3)
    pdf = np.zeros((3, 3))
    pdf[1, 2] = 1.0
    k = np.zeros((3, 3))
    k[1, 2] = 0.5   # i = +1 east
    k[2, 1] = 0.3   # j = +1 north
    k[1, 1] = 0.2
    out = Predictor(g, k).predict(Belief(grid=g, pdf=pdf))
    expected = np.zeros((3, 3))
    expected[2, 2] = 0.3
    expected[1, 2] = 0.2
    np.testing.assert_allclose(out.pdf, expected, atol=1e-15)
    assert out.outside_mass == pytest.approx(0.5, abs=1e-15)
    assert_is_pdf(out)
    # mass already off the grid stays there; a second step loses half of what is left again
    again = Predictor(g, k).predict(out)
    assert again.outside_mass == pytest.approx(0.5 + 0.5 * 0.5 + 0.3 * 0.3, abs=1e-15)
    assert_is_pdf(again)


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_prediction_is_the_linear_convolution_of_eq_2(data):
    g, b = data.draw(grids_and_beliefs(max_cells=24))
    motion = data.draw(wind_drifts(max_nodes=8))
    k = motion.kernel(g.cell_m, data.draw(st.floats(0.5, 5.0)))
    out = Predictor(g, k).predict(b)
    expected = signal.convolve2d(b.pdf, k, mode="same")  # centred, zero-padded
    np.testing.assert_allclose(out.pdf, expected, rtol=0, atol=1e-13)
    lost = b.pdf.sum() - signal.convolve2d(b.pdf, k, mode="same").sum()
    assert out.outside_mass == pytest.approx(b.outside_mass + lost, abs=1e-13)
    assert_is_pdf(out)


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_prediction_conserves_mass_on_a_large_enough_grid(data):
    motion = data.draw(wind_drifts(max_nodes=8))
    cell = data.draw(st.floats(5.0, 50.0))
    dt = data.draw(st.floats(0.5, 3.0))
    k = motion.kernel(cell, dt)
    r = k.shape[0] // 2
    steps = data.draw(st.integers(1, 4))
    # mass starts in the middle block, at least steps * r cells from every edge
    inner = data.draw(st.integers(1, 6))
    n = inner + 2 * steps * r
    g = Grid(west_m=0.0, south_m=0.0, cell_m=cell, nx=n, ny=n)
    raw = np.zeros(g.shape)
    masses = data.draw(st.lists(st.floats(0.01, 1.0), min_size=inner * inner, max_size=inner * inner))
    raw[steps * r:steps * r + inner, steps * r:steps * r + inner] = np.reshape(masses, (inner, inner))
    b = Belief.from_density(g, raw)
    p = Predictor(g, k)
    for _ in range(steps):
        b = p.predict(b)
        assert_is_pdf(b)
        assert b.outside_mass < 1e-12
    assert b.pdf.sum() == pytest.approx(1.0, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_prediction_moves_the_mean_by_the_analytic_drift(data):
    motion = data.draw(wind_drifts(max_nodes=16).filter(lambda m: m.drift_factor > 0.1))
    dt = 1.0
    cell = data.draw(st.floats(2.0, 20.0))
    k = motion.kernel(cell, dt)
    r = k.shape[0] // 2
    g = Grid(west_m=-(r + 2) * cell, south_m=-(r + 2) * cell, cell_m=cell, nx=2 * r + 5, ny=2 * r + 5)
    raw = np.zeros(g.shape)
    raw[r + 2, r + 2] = 1.0  # a point mass at the cell centred on (0, 0) + half a cell
    b = Belief.from_density(g, raw)
    e0, n0 = b.mean_m()
    out = Predictor(g, k).predict(b)
    assert out.outside_mass < 1e-12
    e1, n1 = out.mean_m()
    ae, an = motion.mean_displacement_m(dt)
    scale = motion.drift_factor * motion.v_max_m_s * dt
    # the midpoint quadrature of the small-node strategies is within a few % of the largest drift
    assert e1 - e0 == pytest.approx(ae, abs=0.05 * scale + 1e-9)
    assert n1 - n0 == pytest.approx(an, abs=0.05 * scale + 1e-9)


def test_prediction_of_the_paper_drift_over_many_steps_accumulates_sub_cell_drift():
    # 26.7 m/s * E[cos] over 60 steps on 40 m cells: each step drifts ~half a cell
    m = WindDriftMotion(sigma_direction_rad=0.2, v_max_m_s=40.0)
    g = Grid.centered(center_east_m=0.0, center_north_m=0.0, width_m=4000.0, height_m=2400.0, cell_m=40.0)
    b = gaussian_prior(g, east_m=-600.0, north_m=0.0, sigma_m=100.0)
    e0, n0 = b.mean_m()
    p = Predictor(g, m.kernel(g.cell_m, 1.0))
    for _ in range(60):
        b = p.predict(b)
    assert b.outside_mass < 1e-9
    e1, n1 = b.mean_m()
    assert e1 - e0 == pytest.approx(60 * m.mean_displacement_m(1.0)[0], rel=2e-3)
    assert abs(n1 - n0) < 1e-6


def test_predictor_rejects_even_kernels_and_does_not_alias():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=1.0, nx=4, ny=4)
    with pytest.raises(ValueError):
        Predictor(g, np.ones((2, 3)) / 6)
    k = WindDriftMotion(v_max_m_s=3.0).kernel(1.0, 1.0)
    p = Predictor(g, k)
    a = Belief.from_density(g, np.eye(4) + 0.1)
    b = Belief.from_density(g, np.fliplr(np.eye(4)) + 0.1)
    a_pdf = a.pdf.copy()
    pa = p.predict(a)
    pa_pdf = pa.pdf.copy()
    pb = p.predict(b)
    np.testing.assert_array_equal(a.pdf, a_pdf)  # input untouched
    np.testing.assert_array_equal(pa.pdf, pa_pdf)  # earlier output not overwritten by the cache
    np.testing.assert_allclose(pb.pdf, Predictor(g, k).predict(b).pdf, atol=1e-16)


# --- update (eqs. 3-4) and the evidence q (eq. 6) -------------------------------------------------

def test_update_hand_computed_tiny_grid():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=1.0, nx=2, ny=2)
    b = Belief(grid=g, pdf=np.array([[0.1, 0.2], [0.3, 0.3]]), outside_mass=0.1)
    # no detection with P_D = 0.5 on the west column and 0.0 on the east column
    w = dense_window(g)
    miss = Likelihood(window=w, values=np.array([[0.5, 1.0], [0.5, 1.0]]), outside=1.0)
    post, q = update(b, [miss])
    # q = 0.05 + 0.2 + 0.15 + 0.3 + 0.1 (the off-grid mass is never seen) = 0.8
    assert q == pytest.approx(0.8, abs=1e-15)
    np.testing.assert_allclose(post.pdf, np.array([[0.05, 0.2], [0.15, 0.3]]) / 0.8, rtol=1e-14)
    assert post.outside_mass == pytest.approx(0.1 / 0.8, rel=1e-14)
    assert_is_pdf(post)
    # a detection with the same sensor: evidence = 0.05 + 0.15 = 0.2, off-grid mass dropped
    hit = Likelihood(window=w, values=np.array([[0.5, 0.0], [0.5, 0.0]]), outside=0.0)
    post, ev = update(b, [hit])
    assert ev == pytest.approx(0.2, abs=1e-15)
    np.testing.assert_allclose(post.pdf, [[0.25, 0.0], [0.75, 0.0]], rtol=1e-14)
    assert post.outside_mass == 0.0


def test_q_with_the_paper_sensor_on_a_hand_computed_grid():
    # 3 x 3 cells of 250 m, uniform belief, sensor at 250 m over the centre
    g = Grid(west_m=-375.0, south_m=-375.0, cell_m=250.0, nx=3, ny=3)
    b = Belief.from_density(g, np.ones(g.shape))

    def p(d):
        return 0.8 * 250.0**4 / d**4 * math.exp(-2 * (d / 250 - 1))

    centre, edge, corner = p(250.0), p(250 * math.sqrt(2)), p(250 * math.sqrt(3))
    q_hand = (1 - centre + 4 * (1 - edge) + 4 * (1 - corner)) / 9
    post, q = update(b, [PAPER.likelihood(g, 0.0, 0.0, 250.0, detected=False)])
    assert q == pytest.approx(q_hand, rel=1e-13)
    assert post.pdf[1, 1] == pytest.approx((1 - centre) / 9 / q_hand, rel=1e-13)
    assert post.pdf[0, 0] == pytest.approx((1 - corner) / 9 / q_hand, rel=1e-13)
    # and a detection has evidence 1 - q
    _, ev = update(b, [PAPER.likelihood(g, 0.0, 0.0, 250.0, detected=True)])
    assert ev == pytest.approx(1 - q_hand, rel=1e-13)


def test_empty_update_changes_nothing():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=1.0, nx=3, ny=2)
    b = Belief.from_density(g, np.arange(1.0, 7.0).reshape(2, 3))
    post, q = update(b, [])
    assert q == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(post.pdf, b.pdf, rtol=1e-15)


def test_detection_where_there_is_no_mass_raises():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=10.0, nx=10, ny=10)
    b = Belief.from_density(g, np.ones(g.shape))
    far = PAPER.likelihood(g, 1e5, 1e5, 250.0, detected=True)
    with pytest.raises(ValueError, match="zero likelihood"):
        update(b, [far])


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_update_is_eq_3_against_a_dense_brute_force(data):
    g, b = data.draw(grids_and_beliefs(max_cells=24))
    n = data.draw(st.integers(1, 4))
    lks = []
    for _ in range(n):
        pose = data.draw(poses_on(g, margin_m=500.0, min_alt_m=50.0))
        sensor = data.draw(sensors(max_p_std=0.99))
        lks.append(sensor.likelihood(g, pose.east_m, pose.north_m, pose.alt_m, data.draw(st.booleans())))
    prod = np.ones(g.shape)
    prod_out = 1.0
    for lk in lks:
        prod *= dense(lk, g)
        prod_out *= lk.outside
    unnorm = b.pdf * prod
    ev = unnorm.sum() + b.outside_mass * prod_out
    if ev <= 1e-300:
        with pytest.raises(ValueError):
            update(b, lks)
        return
    post, q = update(b, lks)
    assert q == pytest.approx(ev, rel=1e-12, abs=1e-300)
    np.testing.assert_allclose(post.pdf, unnorm / ev, rtol=1e-10, atol=1e-15)
    assert post.outside_mass == pytest.approx(b.outside_mass * prod_out / ev, rel=1e-10, abs=1e-15)
    assert_is_pdf(post, tol=1e-10)


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_no_detection_keeps_a_pdf_and_q_is_a_probability(data):
    g, b = data.draw(grids_and_beliefs())
    sensor = data.draw(sensors(max_p_std=0.99, same_alphas=True))
    # at or above d_std every P_D <= P_std < 1, so q >= 1 - P_std > 0
    pose = data.draw(poses_on(g, margin_m=2000.0, min_alt_m=sensor.d_std_m, max_alt_m=2 * sensor.d_std_m))
    post, q = update(b, [sensor.likelihood(g, pose.east_m, pose.north_m, pose.alt_m, False)])
    assert 0.0 < q <= 1.0
    assert q >= 1.0 - sensor.p_std - 1e-12
    assert_is_pdf(post)
    # a no-detection never increases the mass of any cell relative to the off-grid mass
    assert post.outside_mass >= b.outside_mass - 1e-15


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_q_is_at_most_one_even_when_nothing_is_seen(data):
    # a sensor whose footprint misses the grid: q must be exactly (not 1 + round-off) <= 1,
    # so that SearchStats.from_q accepts it
    g, b = data.draw(grids_and_beliefs())
    lk = PAPER.likelihood(g, g.east_m + 5000.0, g.north_m + 5000.0, 250.0, detected=False)
    post, q = update(b, [lk])
    assert 0.0 < q <= 1.0
    assert_is_pdf(post)
    # the same holds after the round-off of a prediction and an update
    k = WindDriftMotion(n_speed=8, n_direction=8).kernel(g.cell_m, 1.0)
    b2, _ = update(Predictor(g, k).predict(post), [lk])
    _, q2 = update(b2, [lk])
    assert 0.0 < q2 <= 1.0


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_detection_zeroes_mass_outside_the_footprint(data):
    g, b = data.draw(grids_and_beliefs())
    sensor = data.draw(sensors())
    pose = data.draw(poses_on(g, min_alt_m=20.0))
    lk = sensor.likelihood(g, pose.east_m, pose.north_m, pose.alt_m, detected=True)
    seen = np.zeros(g.shape, dtype=bool)
    seen[lk.window.rows, lk.window.cols] = lk.values > 0
    if (b.pdf * dense(lk, g)).sum() <= 1e-300:
        return
    post, ev = update(b, [lk])
    assert 0.0 < ev <= 1.0
    assert post.outside_mass == 0.0
    assert (post.pdf[~seen] == 0.0).all()
    assert_is_pdf(post)


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_two_likelihoods_equal_sequential_updates_and_the_product(data):
    g, b = data.draw(grids_and_beliefs(max_cells=32))
    lks = []
    for _ in range(2):
        pose = data.draw(poses_on(g, margin_m=300.0, min_alt_m=50.0))
        sensor = data.draw(sensors(max_p_std=0.99))
        lks.append(sensor.likelihood(g, pose.east_m, pose.north_m, pose.alt_m, data.draw(st.booleans())))
    both_dense = dense(lks[0], g) * dense(lks[1], g)
    if (b.pdf * both_dense).sum() + b.outside_mass * lks[0].outside * lks[1].outside <= 1e-200:
        return
    joint, q = update(b, lks)
    # sequential: evidence factorises, p(z1, z2) = p(z1) p(z2 | z1)
    mid, q1 = update(b, [lks[0]])
    seq, q2 = update(mid, [lks[1]])
    assert q == pytest.approx(q1 * q2, rel=1e-10)
    np.testing.assert_allclose(joint.pdf, seq.pdf, rtol=1e-9, atol=1e-15)
    assert joint.outside_mass == pytest.approx(seq.outside_mass, rel=1e-9, abs=1e-15)
    # product: a single likelihood equal to the cell-wise product of the two
    prod = Likelihood(window=dense_window(g), values=both_dense,
                      outside=lks[0].outside * lks[1].outside)
    single, qp = update(b, [prod])
    assert q == pytest.approx(qp, rel=1e-12)
    np.testing.assert_allclose(joint.pdf, single.pdf, rtol=1e-10, atol=1e-15)
    assert joint.outside_mass == pytest.approx(single.outside_mass, rel=1e-10, abs=1e-15)


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_order_of_no_detection_updates_does_not_matter(data):
    g, b = data.draw(grids_and_beliefs(max_cells=32))
    sensor = data.draw(sensors(max_p_std=0.99, same_alphas=True))
    n = data.draw(st.integers(2, 5))
    lks = []
    for _ in range(n):
        pose = data.draw(poses_on(g, margin_m=300.0, min_alt_m=sensor.d_std_m))
        lks.append(sensor.likelihood(g, pose.east_m, pose.north_m, pose.alt_m, False))
    perm = data.draw(st.permutations(range(n)))
    a, qa = update(b, lks)
    c, qc = update(b, [lks[i] for i in perm])
    assert qa == pytest.approx(qc, rel=1e-12)
    np.testing.assert_allclose(a.pdf, c.pdf, rtol=1e-12, atol=1e-300)
    # one at a time, in yet another order
    d, qd = b, 1.0
    for i in reversed(perm):
        d, qi = update(d, [lks[i]])
        qd *= qi
    assert qd == pytest.approx(qa, rel=1e-10)
    np.testing.assert_allclose(d.pdf, a.pdf, rtol=1e-10, atol=1e-300)


def test_update_does_not_modify_its_inputs():
    g = Grid(west_m=0.0, south_m=0.0, cell_m=50.0, nx=10, ny=10)
    b = gaussian_prior(g, east_m=250.0, north_m=250.0, sigma_m=100.0)
    before = b.pdf.copy()
    lk = PAPER.likelihood(g, 250.0, 250.0, 250.0, detected=False)
    values = lk.values.copy()
    update(b, [lk, lk])
    np.testing.assert_array_equal(b.pdf, before)
    np.testing.assert_array_equal(lk.values, values)


@settings(max_examples=30, deadline=None)
@given(st.data())
def test_belief_stays_a_pdf_through_a_search(data):
    g = data.draw(grids(max_cells=24, min_cell_m=10.0))
    b = data.draw(beliefs(g))
    motion = data.draw(st.one_of(st.just(StationaryMotion()), wind_drifts(max_nodes=6)))
    predictor = Predictor(g, motion.kernel(g.cell_m, 1.0))
    sensor = data.draw(sensors(max_p_std=0.95, same_alphas=True))
    q_all = []
    for _ in range(data.draw(st.integers(1, 8))):
        b = predictor.predict(b)
        assert_is_pdf(b, tol=1e-10)
        lks = [sensor.likelihood(g, *data.draw(st.tuples(
            st.floats(g.west_m - 200, g.east_m + 200), st.floats(g.south_m - 200, g.north_m + 200))),
            data.draw(st.floats(sensor.d_std_m, 3 * sensor.d_std_m)), False)
            for _ in range(data.draw(st.integers(0, 3)))]
        b, q = update(b, lks)
        assert_is_pdf(b, tol=1e-10)
        assert 0.0 < q <= 1.0
        q_all.append(q)
    assert len(q_all) >= 1
