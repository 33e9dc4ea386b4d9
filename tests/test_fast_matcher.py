"""The fast 2D pattern matcher (issue 14): the full window's grid point, exactly, for less work.

``FastPatternMatcher`` must return exactly what ``PatternMatcher`` (the full-window grid search) returns,
for the 2D dish and the planar array, with an unknown or a calibrated level, on random formations,
formations far from the beam, sidelobe-prone geometries, exact ties and clipped windows; and whole env
episodes must be identical with ``estimator.matcher: fast`` and ``grid``. The bounds it rests on are
checked against sampled reference values.
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.env.scenario import build_scenario
from rllib_depoint.evaluation.controllers import FollowController
from rllib_depoint.physics.bounds import (
    Grid,
    Pairs,
    RangeExtrema,
    cost_lower_bound,
    cost_range,
)
from rllib_depoint.physics.estimator import PatternMatcher
from rllib_depoint.physics.fast_matcher import FastPatternMatcher
from rllib_depoint.physics.lattice_models import lattice_model
from rllib_depoint.physics.measurement import ProbeNoise
from rllib_depoint.physics.patterns import ParabolicDish, PlanarArray, UniformLinearArray

DISH = ParabolicDish(dims=2)
URA = PlanarArray(n_x=24, n_y=24)
URA_TAYLOR = PlanarArray(n_x=16, n_y=12, taper="taylor", element_exponent_q=1.5, evaluation_angle_deg=(3.0, 8.0))
PATTERNS = {"dish": DISH, "ura": URA}


def _pair(pattern, known_offset=False, halfwidth=1.0):
    kw = dict(search_halfwidth_deg=halfwidth, search_range_deg=5.0, known_offset=known_offset)
    return PatternMatcher(pattern, **kw), FastPatternMatcher(pattern, **kw)


def _case(pattern, rng, n_envs, n_uavs, *, spread=1.5, beam=0.8, offset=None, snr_db=30.0, level_db=0.0):
    """Probes at ``offset`` +- ``spread`` (degrees, per axis), the beam within ``beam`` of 0, noisy powers,
    the window centred on the formation (the env's ``centre`` prior)."""
    centre = np.zeros(2) if offset is None else np.asarray(offset, float)
    pos = np.clip(centre + rng.uniform(-spread, spread, (n_envs, n_uavs, 2)), -5.0, 5.0)
    dep = rng.uniform(-beam, beam, (n_envs, 2))
    gain = pattern.gain_db(pos, dep[:, None, :])
    meas = ProbeNoise(peak_snr_db=snr_db).measure_db(gain, rng) + level_db
    return pos, meas, pos.mean(axis=1)


def _assert_same(grid, fast, pos, meas, prior):
    want = grid.estimate(pos, meas, prior)
    got = fast.estimate(pos, meas, prior)
    assert got.shape == want.shape
    np.testing.assert_array_equal(got, want)


# ------------------------------------------------------------------------------ same grid point
@pytest.mark.parametrize("pattern_name", ["dish", "ura"])
@pytest.mark.parametrize("known_offset", [False, True])
def test_refined_estimates_equal_the_grid_searchs_bit_for_bit(pattern_name, known_offset):
    """Sub-grid refinement from the exact costs of the best point's neighbours: the same parabolic vertex
    as the full window's, on random formations, far starts and at the window's edge."""
    pattern, rng = PATTERNS[pattern_name], np.random.default_rng(11)
    kw = dict(search_halfwidth_deg=1.0, search_range_deg=5.0, known_offset=known_offset, refine=True)
    grid, fast = PatternMatcher(pattern, **kw), FastPatternMatcher(pattern, **kw)
    assert fast.is_fast
    for case in (dict(), dict(offset=(3.0, -2.5), beam=0.5), dict(beam=1.4, spread=0.8)):
        pos, meas, prior = _case(pattern, rng, 200, 3, **case)
        _assert_same(grid, fast, pos, meas, prior)
    # and it refines: off the grid, closer to the truth on noise-free powers
    pos, _, prior = _case(pattern, rng, 200, 3, beam=0.6)
    dep = rng.uniform(-0.6, 0.6, (200, 2))
    clean = pattern.gain_db(pos, dep[:, None, :])
    coarse = FastPatternMatcher(pattern, **{**kw, "refine": False}).estimate(pos, clean, prior)
    fine = fast.estimate(pos, clean, prior)
    assert np.abs(fine - dep).mean() < 0.95 * np.abs(coarse - dep).mean()



@pytest.mark.parametrize("pattern_name", ["dish", "ura"])
@pytest.mark.parametrize("n_uavs", [2, 3, 4])
@pytest.mark.parametrize("known_offset", [False, True])
def test_random_formations_give_the_grid_search_point(pattern_name, n_uavs, known_offset):
    pattern = PATTERNS[pattern_name]
    rng = np.random.default_rng(zlib.crc32(f"{pattern_name}{n_uavs}{known_offset}".encode()))
    grid, fast = _pair(pattern, known_offset)
    assert fast.is_fast
    pos, meas, prior = _case(pattern, rng, 160, n_uavs, spread=rng.uniform(0.3, 2.5))
    if not known_offset:
        meas = meas + rng.normal(0.0, 10.0, (160, 1))  # an unknown common level changes nothing
    _assert_same(grid, fast, pos, meas, prior)


@pytest.mark.parametrize("pattern_name", ["dish", "ura"])
@pytest.mark.parametrize("known_offset", [False, True])
def test_far_starts_give_the_grid_search_point(pattern_name, known_offset):
    """Formations far from the beam (the window does not reach it: the minimum lies on its edge) and
    windows clipped at the edge of the search range (duplicated candidates)."""
    pattern = PATTERNS[pattern_name]
    rng = np.random.default_rng(11 + known_offset)
    grid, fast = _pair(pattern, known_offset)
    for offset in ([3.5, -3.5], [4.6, 4.8], [-4.9, 0.2], [0.0, 3.0]):
        pos, meas, prior = _case(pattern, rng, 80, 3, spread=0.8, offset=offset)
        _assert_same(grid, fast, pos, meas, prior)
    # priors beyond the search range: the window is clipped onto the range's edge
    pos, meas, _ = _case(pattern, rng, 80, 3, spread=2.0)
    _assert_same(grid, fast, pos, meas, rng.uniform(-7.0, 7.0, (80, 2)))


@pytest.mark.parametrize("pattern_name", ["dish", "ura"])
def test_sidelobe_prone_cases_give_the_grid_search_point(pattern_name):
    """Wide formations (probes in sidelobes and nulls), low SNR and gross power errors: many-minimum
    costs where a local search alone would stop in the wrong basin."""
    pattern = PATTERNS[pattern_name]
    rng = np.random.default_rng(5)
    grid, fast = _pair(pattern)
    pos, meas, prior = _case(pattern, rng, 120, 3, spread=4.5, beam=3.0, snr_db=10.0)
    _assert_same(grid, fast, pos, meas, prior)
    pos, meas, prior = _case(pattern, rng, 120, 4, spread=3.0)
    meas = meas + rng.normal(0.0, 6.0, meas.shape)  # powers that match no candidate well
    _assert_same(grid, fast, pos, meas, prior)
    grid_k, fast_k = _pair(pattern, known_offset=True)
    pos, meas, prior = _case(pattern, rng, 120, 2, spread=4.0, beam=2.0, snr_db=5.0, level_db=3.0)
    _assert_same(grid_k, fast_k, pos, meas, prior)


def test_exact_ties_break_as_the_grid_search():
    """Noiseless powers of two probes with an unknown level: every candidate equidistant from both has
    cost 0 exactly, and the grid search returns the first of them in window order."""
    grid, fast = _pair(DISH, halfwidth=0.5)
    pos = np.broadcast_to(np.array([[-0.6, 0.0], [0.6, 0.0]]), (16, 2, 2)).copy()
    dep = np.zeros((16, 2))
    dep[:, 1] = np.linspace(-0.4, 0.4, 16)
    meas = DISH.gain_db(pos, dep[:, None, :])
    cost = grid.costs(pos, meas, grid.candidates(dep))
    assert np.all((cost == cost.min(axis=1, keepdims=True)).sum(axis=1) > 1)  # ties do occur
    _assert_same(grid, fast, pos, meas, dep)


def test_window_sizes_and_block_layouts_give_the_grid_search_point():
    rng = np.random.default_rng(8)
    pos, meas, prior = _case(DISH, rng, 60, 3)
    for halfwidth in (0.05, 0.3, 1.0, 1.5):
        for blocks in ((8, 4), (8, 4, 2), (16, 8, 4, 2), (6, 3), (5,)):
            kw = dict(search_halfwidth_deg=halfwidth, search_range_deg=5.0)
            fast = FastPatternMatcher(DISH, block_sizes=blocks, descent_radius=0, **kw)
            _assert_same(PatternMatcher(DISH, **kw), fast, pos, meas, prior)


def test_taylor_planar_array_gives_the_same_point_within_rounding():
    """A Taylor-weighted array's factor goes through a matrix product whose rounding depends on the array
    shape, so the exact costs of a candidate subset may differ from the full window's in the last bit:
    the same point but for exact near-ties, never further than one grid cell."""
    rng = np.random.default_rng(3)
    grid, fast = _pair(URA_TAYLOR)
    pos, meas, prior = _case(URA_TAYLOR, rng, 150, 3)
    want, got = grid.estimate(pos, meas, prior), fast.estimate(pos, meas, prior)
    same = np.all(want == got, axis=1)
    assert same.mean() >= 0.999
    assert np.abs(want - got).max() <= URA_TAYLOR.candidate_step_deg + 1e-12


def test_unsupported_cases_fall_back_to_the_grid_search():
    rng = np.random.default_rng(4)
    for pattern in (ParabolicDish(), UniformLinearArray(n_elements=16, library_halfwidth_deg=5.5)):
        fast = FastPatternMatcher(pattern, search_halfwidth_deg=1.0)
        assert not fast.is_fast  # 1D: the grid search is already fast
        pos = rng.uniform(-2, 2, (30, 2, 1))
        meas = pattern.gain_db(pos, np.zeros((30, 1, 1)))
        _assert_same(PatternMatcher(pattern, search_halfwidth_deg=1.0), fast, pos, meas, np.zeros((30, 1)))
    pos, meas, prior = _case(DISH, rng, 20, 3)
    # a batch below min_envs takes the grid search (less per-call overhead), with the same answer
    grid, fast = _pair(DISH)
    _assert_same(grid, fast, pos[:1], meas[:1], prior[:1])
    with pytest.raises(ValueError):
        FastPatternMatcher(DISH, block_sizes=(8, 3))


# ----------------------------------------------------------------------------------- in the env
SCENARIOS = [
    ("parabolic_2d", 2, {}), ("parabolic_2d", 3, {}), ("parabolic_2d", 4, {}), ("ura_2d", 3, {}),
    ("parabolic_2d", 2, {"estimator.gain_offset": "calibrated"}),
    ("parabolic_2d", 3, {"estimator.prior": "previous", "estimator.prior_limit_deg": 1.5}),
]


@pytest.mark.parametrize("yaml, n_uavs, overrides", SCENARIOS)
def test_env_episodes_are_identical_with_the_fast_and_the_grid_matcher(yaml, n_uavs, overrides):
    """Random-action steps from random starts (the benchmark's episodes) and follow-controller steps (the
    evaluation's): every estimate, error and observation equal."""
    base = load_scenario(f"env/{yaml}.yaml", n_uavs=n_uavs, **{"episode.length": 60, **overrides})
    assert base.estimator.matcher == "fast"  # the default
    envs = {kind: BatchedDepointEnv(base.model_copy(update={"estimator": base.estimator.model_copy(
        update={"matcher": kind})}), num_envs=32) for kind in ("fast", "grid")}
    assert isinstance(envs["fast"].scenario.matcher, FastPatternMatcher)
    assert type(envs["grid"].scenario.matcher) is PatternMatcher
    rng = np.random.default_rng(zlib.crc32(f"{yaml}{n_uavs}{overrides}".encode()))
    actions = rng.uniform(-1, 1, (30, 32, n_uavs, 2))
    obs = {k: e.reset(seed=7) for k, e in envs.items()}
    np.testing.assert_array_equal(obs["fast"], obs["grid"])
    for t in range(30):
        out = {k: e.step(actions[t]) for k, e in envs.items()}
        np.testing.assert_array_equal(out["fast"][0], out["grid"][0])
        for key in ("estimate_deg", "error_deg", "positions_deg"):
            np.testing.assert_array_equal(out["fast"][3][key], out["grid"][3][key])
    ctrl = {k: FollowController(e) for k, e in envs.items()}
    for k, e in envs.items():
        obs[k] = e.reset(seed=9, positions_deg=ctrl[k].initial_positions_deg(e))
        ctrl[k].reset(e)
    for _ in range(40):
        out = {k: e.step(ctrl[k].act(obs[k], e)) for k, e in envs.items()}
        obs = {k: o[0] for k, o in out.items()}
        np.testing.assert_array_equal(out["fast"][3]["estimate_deg"], out["grid"][3]["estimate_deg"])


def test_matcher_field_is_validated():
    from rllib_depoint.errors import ConfigError

    with pytest.raises(ConfigError, match="matcher"):
        load_scenario("env/parabolic_2d.yaml", **{"estimator.matcher": "quick"})
    sc = build_scenario(load_scenario("env/parabolic_1d.yaml"))
    assert not sc.matcher.is_fast  # 1D scenarios keep the grid search


# --------------------------------------------------------------------------------------- bounds
def test_range_extrema_match_brute_force():
    rng = np.random.default_rng(0)
    for n in (1, 2, 7, 64, 601):
        values = rng.normal(size=n)
        ext = RangeExtrema(values)
        lo = rng.integers(0, n, 500)
        hi = np.minimum(lo + rng.integers(0, n, 500), n - 1)
        mn, mx = ext(lo, hi)
        np.testing.assert_array_equal(mn, [values[a:b + 1].min() for a, b in zip(lo, hi)])
        np.testing.assert_array_equal(mx, [values[a:b + 1].max() for a, b in zip(lo, hi)])


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_cost_lower_bound_is_below_every_residual_choice_and_tight(n):
    rng = np.random.default_rng(n)
    p = 4000
    mid = rng.normal(0.0, 2.0, (n, p))
    half = rng.uniform(0.0, 1.5, (n, p)) ** 2
    lo, hi = mid - half, mid + half
    # the exact minimum over the box: min_c sum dist(c, [lo, hi])^2, by a fine search over c
    c = np.linspace(lo.min() - 1, hi.max() + 1, 4001)[:, None, None]
    exact = (np.maximum(lo - c, 0) + np.maximum(c - hi, 0)) ** 2
    exact = exact.sum(axis=1).min(axis=0)
    bound = cost_lower_bound(lo, hi, known_offset=False)
    assert np.all(bound <= exact + 1e-9)
    assert np.median(bound / np.maximum(exact, 1e-12)) > 0.95  # nearly exact (Newton-dual bound)
    for _ in range(20):  # and below the cost of any residuals in the box
        r = lo + rng.uniform(0, 1, (n, p)) * (hi - lo)
        assert np.all(bound <= ((r - r.mean(axis=0)) ** 2).sum(axis=0) + 1e-9)
        assert np.all(cost_lower_bound(lo, hi, True) <= (r**2).sum(axis=0) + 1e-9)
    np.testing.assert_allclose(cost_lower_bound(lo, hi, True),
                               ((np.maximum(lo, 0) + np.maximum(-hi, 0)) ** 2).sum(axis=0))


@pytest.mark.parametrize("pattern_name", ["dish", "ura"])
def test_block_intervals_hold_every_reference_value_and_points_are_within_their_error(pattern_name):
    pattern = PATTERNS[pattern_name]
    rng = np.random.default_rng(1)
    model = lattice_model(pattern, 6.0)
    e, n, size = 40, 3, 41
    grid_m = PatternMatcher(pattern, search_halfwidth_deg=1.0)
    pos = rng.uniform(-5, 5, (e, n, 2))
    prior = rng.uniform(-5, 5, (e, 2))
    cand = grid_m.candidates(prior).reshape(e, size, size, 2)  # (env, i, j, axis)
    az, el = cand[:, :, 0, 0], cand[:, 0, :, 1]
    ctx = model.prepare(pos, az, el)
    ref = pattern.reference_db(pos[:, :, None, None, :], cand[:, None])  # (E, N, L, L)
    # every candidate as a point
    env = np.repeat(np.arange(e), size * size)
    ii, jj = np.repeat(np.arange(size), size), np.tile(np.arange(size), size)
    val, half = model.point_db(ctx, Pairs(e, env), np.tile(ii, e), np.tile(jj, e))
    want = ref.transpose(1, 0, 2, 3).reshape(n, -1)
    assert np.all(np.abs(val - want) <= half)
    # random blocks, as pairs and on a grid, hold every candidate's value inside them
    for tight in (True, False):
        for _ in range(5):
            i0, j0 = rng.integers(0, size, 2)
            i1, j1 = min(size - 1, i0 + rng.integers(0, 9)), min(size - 1, j0 + rng.integers(0, 9))
            lo, hi = model.interval_db(ctx, Pairs(e, np.arange(e)), np.full(e, i0), np.full(e, i1),
                                       np.full(e, j0), np.full(e, j1), tight=tight)
            block = ref[:, :, i0:i1 + 1, j0:j1 + 1].reshape(e, n, -1)
            assert np.all(lo.T[..., None] <= block) and np.all(block <= hi.T[..., None])
        lo0 = np.arange(0, size, 8)
        hi0 = np.minimum(lo0 + 8, size) - 1
        g_lo, g_hi = model.interval_db(ctx, Grid(e), lo0, hi0, lo0, hi0, tight=tight)
        b = lo0.size
        g_lo, g_hi = g_lo.reshape(n, b, b, e), g_hi.reshape(n, b, b, e)
        for bi in range(b):
            for bj in range(b):
                block = ref[:, :, lo0[bi]:hi0[bi] + 1, lo0[bj]:hi0[bj] + 1].reshape(e, n, -1)
                assert np.all(g_lo[:, bi, bj].T[..., None] <= block)
                assert np.all(block <= g_hi[:, bi, bj].T[..., None])


def test_cost_range_brackets_the_cost():
    rng = np.random.default_rng(2)
    meas, ref = rng.normal(size=(3, 500)), rng.normal(size=(3, 500))
    half = rng.uniform(0, 0.3, (3, 500))
    for known in (False, True):
        lo, hi = cost_range(meas, ref, half, known)
        for _ in range(20):
            r = meas - (ref + rng.uniform(-1, 1, ref.shape) * half)
            if not known:
                r = r - r.mean(axis=0)
            cost = (r**2).sum(axis=0)
            assert np.all(lo <= cost + 1e-12) and np.all(cost <= hi + 1e-12)



@pytest.mark.parametrize("known_offset", [False, True])
def test_compiled_dish_bounds_hold_every_candidates_cost_and_agree_with_the_numpy_bounds(known_offset):
    """The dish's fused kernels (``dish_kernels``, what the matcher runs) bound the grid search's own costs:
    a block's lower bound is below every candidate's cost in it, a point's cost range brackets it; and the
    point and tight block bounds are the numpy composition's (``LatticeModel``) to rounding."""
    from rllib_depoint.physics.bounds import LatticeModel

    rng = np.random.default_rng(7)
    model = lattice_model(DISH, 6.0)
    e, n, size = 30, 3, 41
    grid_m = PatternMatcher(DISH, search_halfwidth_deg=1.0, known_offset=known_offset)
    pos, meas, prior = _case(DISH, rng, e, n, spread=2.0, beam=1.5)
    cand = grid_m.candidates(prior)  # (E, G, 2), G = size * size, candidate g = i * size + j
    cost = grid_m.costs(pos, meas, cand).reshape(e, size, size)  # the grid search's costs
    c3 = cand.reshape(e, size, size, 2)
    ctx = model.prepare(pos, c3[:, :, 0, 0], c3[:, 0, :, 1])
    meas_t = meas.T.copy()
    # every candidate as a point
    env = np.repeat(np.arange(e), size * size)
    ii, jj = np.tile(np.repeat(np.arange(size), size), e), np.tile(np.arange(size), e * size)
    lo, hi = model.point_cost_ranges(ctx, meas_t, Pairs(e, env), ii, jj, known_offset)
    exact = cost.reshape(-1)
    assert np.all(lo <= exact + 1e-9) and np.all(exact <= hi + 1e-9)
    want_lo, want_hi = LatticeModel.point_cost_ranges(model, ctx, meas_t, Pairs(e, env), ii, jj, known_offset)
    np.testing.assert_allclose(lo, want_lo, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(hi, want_hi, rtol=1e-9, atol=1e-9)
    # random blocks as pairs (tight) and the level-0 grid (both), against the block's cheapest candidate
    i0, j0 = rng.integers(0, size, (2, 400))
    i1, j1 = np.minimum(i0 + rng.integers(0, 7, 400), size - 1), np.minimum(j0 + rng.integers(0, 7, 400), size - 1)
    benv = rng.integers(0, e, 400)
    order = np.argsort(benv, kind="stable")
    benv, i0, i1, j0, j1 = benv[order], i0[order], i1[order], j0[order], j1[order]
    bound = model.block_lower_bounds(ctx, meas_t, Pairs(e, benv), i0, i1, j0, j1, known_offset)
    cheapest = np.array([cost[k, a:b + 1, c:d + 1].min() for k, a, b, c, d in zip(benv, i0, i1, j0, j1)])
    assert np.all(bound <= cheapest + 1e-9)
    want = LatticeModel.block_lower_bounds(model, ctx, meas_t, Pairs(e, benv), i0, i1, j0, j1, known_offset)
    np.testing.assert_allclose(bound, want, rtol=1e-9, atol=1e-9)
    lo0 = np.arange(0, size, 6)
    hi0 = np.minimum(lo0 + 6, size) - 1
    b = lo0.size
    for tight in (True, False):
        g = model.block_lower_bounds(ctx, meas_t, Grid(e), lo0, hi0, lo0, hi0, known_offset, tight=tight)
        g = g.reshape(b, b, e)
        for bi in range(b):
            for bj in range(b):
                block = cost[:, lo0[bi]:hi0[bi] + 1, lo0[bj]:hi0[bj] + 1].reshape(e, -1).min(axis=1)
                assert np.all(g[bi, bj] <= block + 1e-9)
        assert np.median(g) > 0.0  # and they bound something: most blocks are far from the minimum
