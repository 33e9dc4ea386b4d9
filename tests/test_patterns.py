"""AUT radiation patterns against their analytic values (issue 2, physics 1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rllib_depoint.physics.patterns import (
    GAIN_FLOOR_DB,
    ParabolicDish,
    PlanarArray,
    UniformLinearArray,
    half_power_beamwidth_deg,
)


def _first_sidelobe_db(cut_db, start_deg: float, sign: float, max_deg: float = 40.0, step: float = 1e-4):
    """Level (relative to the peak at ``start_deg``) and angle of the first sidelobe on one side of the beam:
    walk out of the main lobe to its first null, then take the highest point up to the next null."""
    theta = start_deg + sign * np.arange(0.0, max_deg, step)
    g = cut_db(theta)
    g = g - g[0]
    d = np.diff(g)
    first_min = np.nonzero((d[:-1] < 0) & (d[1:] >= 0))[0][0] + 1  # the first null
    after = first_min + np.nonzero((d[first_min:-1] > 0) & (d[first_min + 1:] <= 0))[0][0] + 1  # next peak
    return float(g[after]), float(theta[after])


def _peak_sidelobe_db(cut_db, start_deg: float, max_deg: float = 60.0, step: float = 1e-3) -> float:
    """Highest sidelobe (dB relative to the peak) of a cut on both sides, outside the main lobe's nulls."""
    worst = -np.inf
    for sign in (+1.0, -1.0):
        theta = start_deg + sign * np.arange(0.0, max_deg, step)
        g = cut_db(theta)
        g = g - g[0]
        d = np.diff(g)
        first_min = np.nonzero((d[:-1] < 0) & (d[1:] >= 0))[0][0] + 1
        worst = max(worst, float(g[first_min:].max()))
    return worst


# --------------------------------------------------------------------------------------------- dish
@pytest.mark.parametrize("taper_p, hpbw_coeff, sidelobe_db", [(0, 59.0, -17.6), (1, 72.7, -24.6)])
@pytest.mark.parametrize("diameter_m, frequency_hz", [(0.6, 14.25e9), (1.2, 20e9)])
def test_dish_hpbw_and_first_sidelobe(taper_p, hpbw_coeff, sidelobe_db, diameter_m, frequency_hz):
    dish = ParabolicDish(diameter_m=diameter_m, frequency_hz=frequency_hz, taper_p=taper_p)
    expected_hpbw = hpbw_coeff * dish.wavelength_m / diameter_m
    assert dish.hpbw_deg() == pytest.approx(expected_hpbw, rel=0.01)

    def cut(theta):
        return dish.off_axis_gain_db(theta)

    for sign in (+1.0, -1.0):
        level, _ = _first_sidelobe_db(cut, 0.0, sign)
        assert level == pytest.approx(sidelobe_db, abs=0.2)


def test_dish_boresight_is_0db_and_symmetric():
    dish = ParabolicDish()
    theta = np.linspace(0.0, 10.0, 2001)
    assert dish.off_axis_gain_db(np.array([0.0]))[0] == pytest.approx(0.0, abs=1e-12)
    assert np.all(dish.off_axis_gain_db(theta) <= 1e-12)
    np.testing.assert_allclose(dish.off_axis_gain_db(theta), dish.off_axis_gain_db(-theta))


def test_dish_2d_is_rotationally_symmetric_about_the_beam():
    dish = ParabolicDish(dims=2)
    beam = np.array([0.7, -0.4])
    # points at the same great-circle distance from the beam in different directions see the same gain
    r = 1.1
    phi = np.linspace(0.0, 2 * np.pi, 17)
    # small offsets in (az cos(el), el): to first order these are at great-circle distance r
    el = np.radians(beam[1])
    pts = np.stack([beam[0] + r * np.cos(phi) / np.cos(el), beam[1] + r * np.sin(phi)], axis=-1)
    g = dish.gain_db(pts, beam)
    assert np.ptp(g) < 0.05
    # and the 2D pattern along a pure-elevation cut equals the 1D pattern
    theta = np.linspace(-3.0, 3.0, 121)
    d2 = dish.gain_db(np.stack([np.zeros_like(theta), theta], -1), np.zeros(2))
    d1 = ParabolicDish().gain_db(theta[:, None], np.zeros(1))
    np.testing.assert_allclose(d2, d1, atol=1e-9)


def test_dish_beam_follows_the_depointing():
    dish = ParabolicDish()
    theta = np.arange(-5.0, 5.0, 0.001)[:, None]
    for beam in (-1.3, 0.0, 0.42, 2.0):
        g = dish.gain_db(theta, np.array([beam]))
        assert theta[np.argmax(g), 0] == pytest.approx(beam, abs=1e-3)


# ---------------------------------------------------------------------------------------------- ULA
@pytest.mark.parametrize("n_elements", [20, 32])
@pytest.mark.parametrize("steer_deg", [0.0, 5.0, 20.0, 40.0])
def test_ula_hpbw(n_elements, steer_deg):
    spacing = 0.5
    ula = UniformLinearArray(n_elements=n_elements, spacing_wl=spacing, evaluation_angle_deg=steer_deg,
                             library_halfwidth_deg=1.0)
    expected = 50.8 / (n_elements * spacing * np.cos(np.radians(steer_deg)))
    assert ula.hpbw_deg() == pytest.approx(expected, rel=0.03)


@pytest.mark.parametrize("q", [0.0, 1.0])
@pytest.mark.parametrize("steer_rel_deg", [-3.0, 0.0, 1.37, 4.0])
def test_ula_main_beam_at_the_steering_angle(q, steer_rel_deg):
    ula = UniformLinearArray(n_elements=20, spacing_wl=0.5, element_exponent_q=q, evaluation_angle_deg=5.0,
                             library_halfwidth_deg=1.0)
    theta = np.arange(-20.0, 20.0, 0.001)[:, None]
    g = ula.gain_db(theta, np.array([steer_rel_deg]))
    peak = theta[np.argmax(g), 0]
    if q == 0.0:
        assert peak == pytest.approx(steer_rel_deg, abs=1.5e-3)
    else:
        # the cos^q element pattern pulls the peak a little towards broadside (a few hundredths of a degree)
        assert peak == pytest.approx(steer_rel_deg, abs=0.02 * ula.hpbw_deg())


@pytest.mark.parametrize("spacing_wl, steer_deg", [(1.0, 10.0), (1.0, -25.0), (2.0, 5.0), (1.5, 0.0)])
def test_ula_grating_lobes(spacing_wl, steer_deg):
    """Grating lobes appear where sin(theta_g) = sin(theta_0) +- m lambda/d, at full (array-factor) gain."""
    ula = UniformLinearArray(n_elements=16, spacing_wl=spacing_wl, element_exponent_q=0.0,
                             evaluation_angle_deg=steer_deg, library_halfwidth_deg=1.0)
    s0 = np.sin(np.radians(steer_deg))
    lobes = [np.degrees(np.arcsin(s0 + m / spacing_wl)) for m in (-3, -2, -1, 1, 2, 3)
             if abs(s0 + m / spacing_wl) < 0.99]
    assert lobes, "test case should have a visible grating lobe"
    zero = np.zeros(1)
    for lobe in lobes:
        rel = lobe - steer_deg
        assert ula.gain_db(np.array([[rel]]), zero)[0] == pytest.approx(0.0, abs=1e-9)
        # and it is the peak of its lobe
        theta = rel + np.arange(-3.0, 3.0, 0.001)
        g = ula.gain_db(theta[:, None], zero)
        assert theta[np.argmax(g)] == pytest.approx(rel, abs=1.5e-3)
    # elsewhere (away from main beam and grating lobes) the gain is well below the peak
    theta = np.arange(-80.0, 80.0, 0.01)
    away = np.all(np.abs(theta[:, None] - np.array([steer_deg] + lobes)[None]) > 8.0, axis=1)
    g = ula.gain_db((theta[away] - steer_deg)[:, None], zero)
    assert g.max() < -10.0


def test_half_wavelength_ula_has_no_grating_lobe():
    ula = UniformLinearArray(n_elements=16, spacing_wl=0.5, element_exponent_q=0.0, evaluation_angle_deg=30.0,
                             library_halfwidth_deg=1.0)
    assert _peak_sidelobe_db(lambda t: ula.gain_db(t[:, None], np.zeros(1)), 0.0, max_deg=55.0) < -12.5


def test_ula_uniform_sidelobe_and_taylor_taper_lowers_it():
    kw = dict(n_elements=24, spacing_wl=0.5, element_exponent_q=0.0, evaluation_angle_deg=5.0,
              library_halfwidth_deg=1.0)
    uniform = UniformLinearArray(taper="uniform", **kw)
    tapered = UniformLinearArray(taper="taylor", taylor_sidelobe_db=-30.0, **kw)

    def sll(p):
        return _peak_sidelobe_db(lambda t: p.gain_db(t[:, None], np.zeros(1)), 0.0, max_deg=60.0)

    assert sll(uniform) == pytest.approx(-13.26, abs=0.3)
    assert sll(tapered) < -28.0
    # the taper's price: a wider beam
    assert tapered.hpbw_deg() > 1.1 * uniform.hpbw_deg()


def test_ula_peak_drops_with_scan_by_the_element_pattern():
    for q in (1.0, 2.0):
        for steer in (0.0, 30.0):
            ula = UniformLinearArray(n_elements=20, element_exponent_q=q, evaluation_angle_deg=steer,
                                     library_halfwidth_deg=1.0)
            theta = np.arange(-3.0, 3.0, 0.001)[:, None]
            peak = ula.gain_db(theta, np.zeros(1)).max()
            expected = 10 * q * np.log10(np.cos(np.radians(steer)) ** 2)
            assert peak == pytest.approx(expected, abs=0.05)
            assert peak >= expected - 1e-9  # the peak moves towards broadside, where the element gain is higher


# ---------------------------------------------------------------------------------------------- URA
@pytest.mark.parametrize("taper", ["uniform", "taylor"])
@pytest.mark.parametrize("beam", [(0.0, 0.0), (1.2, -0.7), (-2.5, 1.9)])
def test_ura_beam_peak_at_the_steered_direction(taper, beam):
    ura = PlanarArray(n_x=16, n_y=12, taper=taper, element_exponent_q=0.0, evaluation_angle_deg=(0.0, 5.0))
    beam = np.asarray(beam)
    step = 0.01
    ax = np.arange(-1.0, 1.0 + step / 2, step)
    az, el = np.meshgrid(beam[0] + ax, beam[1] + ax, indexing="ij")
    g = ura.gain_db(np.stack([az, el], -1), beam)
    i, j = np.unravel_index(np.argmax(g), g.shape)
    assert az[i, j] == pytest.approx(beam[0], abs=step / 2 + 1e-9)
    assert el[i, j] == pytest.approx(beam[1], abs=step / 2 + 1e-9)
    assert g.max() == pytest.approx(0.0, abs=1e-9)


def test_ura_taylor_taper_lowers_sidelobes_in_both_planes():
    kw = dict(n_x=16, n_y=16, element_exponent_q=0.0, evaluation_angle_deg=(0.0, 5.0))
    uniform = PlanarArray(taper="uniform", **kw)
    tapered = PlanarArray(taper="taylor", taylor_sidelobe_db=-30.0, **kw)
    zero = np.zeros(2)
    for axis in (0, 1):
        def cut(p, axis=axis):
            def f(t):
                d = np.zeros(t.shape + (2,))
                d[..., axis] = t
                return p.gain_db(d, zero)
            return f

        su = _peak_sidelobe_db(cut(uniform), 0.0, max_deg=40.0)
        st = _peak_sidelobe_db(cut(tapered), 0.0, max_deg=40.0)
        assert su == pytest.approx(-13.2, abs=0.4)
        assert st < -28.0


def test_ura_hpbw_matches_the_linear_array():
    ura = PlanarArray(n_x=20, n_y=20, element_exponent_q=0.0, evaluation_angle_deg=(0.0, 0.0))
    ula = UniformLinearArray(n_elements=20, element_exponent_q=0.0, evaluation_angle_deg=0.0,
                             library_halfwidth_deg=1.0)
    assert ura.hpbw_deg() == pytest.approx(ula.hpbw_deg(), rel=1e-3)


# ------------------------------------------------------------------------------- reference patterns
def test_dish_reference_equals_gain_on_grid_points():
    for dims in (1, 2):
        dish = ParabolicDish(dims=dims)
        step = dish.reference_step_deg
        k = np.arange(-200, 201)
        if dims == 1:
            direction = (k * step)[:, None]
            beam = np.zeros(1)
        else:  # along an elevation cut the off-axis angle is exactly the elevation offset
            direction = np.stack([np.zeros(k.size), k * step], -1)
            beam = np.zeros(2)
        np.testing.assert_allclose(dish.reference_db(direction, beam), dish.gain_db(direction, beam),
                                   atol=1e-8)


def test_dish_reference_interpolates_closely_in_the_main_lobe():
    dish = ParabolicDish()
    theta = np.linspace(-2.0, 2.0, 4001)[:, None]  # main lobe (first null ~3 deg)
    for beam in (0.0, 0.35, -0.8):
        err = dish.reference_db(theta, np.array([beam])) - dish.gain_db(theta, np.array([beam]))
        assert np.abs(err).max() < 0.05


def test_ula_reference_equals_gain_on_library_grid_points():
    ula = UniformLinearArray(n_elements=20, evaluation_angle_deg=5.0, library_halfwidth_deg=5.5)
    angles = np.arange(-100, 101) * ula.reference_step_deg  # on the 0.05 deg angle grid
    steers = np.arange(-450, 451, 37) * ula.candidate_step_deg  # on the 0.01 deg steering library
    a, s = np.meshgrid(angles, steers, indexing="ij")
    ref = ula.reference_db(a[..., None], s[..., None])
    true = ula.gain_db(a[..., None], s[..., None])
    # libraries are floored at GAIN_FLOOR_DB like the true pattern; compare the whole range
    np.testing.assert_allclose(ref, true, atol=1e-6)


def test_ura_reference_is_the_pattern_itself():
    ura = PlanarArray(n_x=8, n_y=8)
    rng = np.random.default_rng(0)
    d, b = rng.uniform(-3, 3, (50, 2)), rng.uniform(-1, 1, (50, 2))
    np.testing.assert_array_equal(ura.reference_db(d, b), ura.gain_db(d, b))


# ------------------------------------------------------------------------------------- gain floor
def _all_patterns():
    return [
        ParabolicDish(taper_p=0), ParabolicDish(taper_p=1), ParabolicDish(dims=2, taper_p=2),
        UniformLinearArray(n_elements=16, library_halfwidth_deg=5.5),
        UniformLinearArray(n_elements=24, spacing_wl=1.0, taper="taylor", library_halfwidth_deg=5.5),
        PlanarArray(n_x=8, n_y=12), PlanarArray(n_x=12, n_y=12, taper="taylor", spacing_wl=1.0),
    ]


@pytest.mark.parametrize("pattern", _all_patterns(), ids=lambda p: f"{type(p).__name__}-{p.dims}d")
def test_no_nan_or_inf_anywhere(pattern):
    rng = np.random.default_rng(1)
    d = pattern.dims
    # nulls of every pattern family are hit on a fine grid; include exact zeros and the horizon
    axis = np.concatenate([np.arange(-90.0, 90.0 + 1e-9, 0.01), [0.0, 1e-12, -1e-12, 89.999999]])
    if d == 1:
        direction = axis[:, None]
    else:
        direction = np.concatenate([np.stack([axis, np.zeros_like(axis)], -1),
                                    np.stack([np.zeros_like(axis), np.clip(axis, -89.9, 89.9)], -1),
                                    rng.uniform(-30, 30, (5000, 2))])
    for beam in (np.zeros(d), np.full(d, 0.37), rng.uniform(-5, 5, d)):
        for fn in (pattern.gain_db, pattern.reference_db):
            g = fn(direction, beam)
            assert np.all(np.isfinite(g))
            assert g.min() >= GAIN_FLOOR_DB - 1e-9
            assert g.max() <= 1e-9


def test_dish_exact_nulls_hit_the_floor():
    from scipy.special import jn_zeros

    for p in (0, 1):
        dish = ParabolicDish(taper_p=p)
        # nulls where J_{p+1}(u) = 0, u = pi D / lambda sin(theta)
        u = jn_zeros(p + 1, 3)
        theta = np.degrees(np.arcsin(u * dish.wavelength_m / (np.pi * dish.diameter_m)))
        g = dish.off_axis_gain_db(theta)
        assert np.all(np.isfinite(g))
        assert np.all(g < -60.0)
        assert np.all(g >= GAIN_FLOOR_DB)


def test_ula_exact_nulls_hit_the_floor():
    ula = UniformLinearArray(n_elements=16, spacing_wl=0.5, evaluation_angle_deg=0.0, library_halfwidth_deg=1.0)
    null = np.degrees(np.arcsin(np.arange(1, 5) / (16 * 0.5)))
    g = ula.gain_db(null[:, None], np.zeros(1))
    assert np.all(np.isfinite(g)) and np.all(g >= GAIN_FLOOR_DB) and np.all(g < -60.0)


def test_half_power_beamwidth_helper_on_a_gaussian_beam():
    hpbw = 2.0

    def cut(t):  # -3.0103 dB at t = +-hpbw/2 by construction
        return -3.0103 * (t / (hpbw / 2)) ** 2

    assert half_power_beamwidth_deg(cut) == pytest.approx(hpbw, rel=1e-4)
    # and around an offset start (a steered cut)
    assert half_power_beamwidth_deg(lambda t: cut(t - 1.5), start_deg=1.5) == pytest.approx(hpbw, rel=1e-4)


@pytest.mark.parametrize("q", [0.5, 1.0, 2.0])
def test_element_exponent_q_is_an_amplitude_exponent(q):
    """element_exponent_q applies to the amplitude: at the beam peak (array factor 1) the gain is
    cos^(2q) in power, 20 q log10(cos theta) dB, theta the angle from the array normal."""
    ula = UniformLinearArray(n_elements=16, element_exponent_q=q, evaluation_angle_deg=30.0, library_halfwidth_deg=1.0)
    assert ula.gain_db(np.array([[0.0]]), np.array([0.0]))[0] == pytest.approx(
        10.0 * math.log10(math.cos(math.radians(30.0)) ** (2 * q)), abs=1e-9)
    ura = PlanarArray(n_x=8, n_y=8, element_exponent_q=q, evaluation_angle_deg=(0.0, 40.0))
    assert ura.gain_db(np.zeros((1, 2)), np.zeros(2))[0] == pytest.approx(
        20.0 * q * math.log10(math.cos(math.radians(40.0))), abs=1e-6)
