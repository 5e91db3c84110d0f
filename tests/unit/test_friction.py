"""The friction models of the plant core: the Inteco polynomial (7) and the pseudo-static LuGre model (8).

Where the expected numbers come from:

* Inteco: the check values of Inteco's fit (docs/MODEL.md, "Friction": peak 0.3954 at 0.1875, mu(1) ~ 0.399).
* LuGre closed form: a numerical steady state of the distributed LuGre model of Canudas de Wit et al.
  2003, computed here by the method of lines and marched in time with scipy's solve_ivp; the tolerance
  is the scheme's own discretisation error, measured by grid refinement in the test.
* Peaks: an independent, vectorised implementation of formula (8) (as written in docs/MODEL.md, "Friction")
  maximised by brute force on a 1e-6 slip grid.
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.sparse import diags

from plant.friction import (FIG3_SPEEDS, ROAD_CONDITIONS, IntecoPolynomial, PseudoStaticLuGre, find_peak,
                            interpolate, make_friction, peak_table)
from plant.parameters import resolve

ROADS = tuple(ROAD_CONDITIONS)


def lugre(road="dry"):
    return PseudoStaticLuGre(theta=ROAD_CONDITIONS[road])


# -- Inteco polynomial (7) ----------------------------------------------------------------------------

def test_inteco_check_values():
    """Inteco's fit (docs/MODEL.md, "Friction"): peak mu = 0.3954 at lambda = 0.1875, mu(1) ~ 0.399.

    The check values are rounded to 4 (peak) and 3 (mu(1)) decimals, so they hold to half a unit of
    the last decimal: 5e-5 and 5e-4.
    """
    model = IntecoPolynomial()
    peak = find_peak(model, 0.0)
    assert abs(peak.slip - 0.1875) <= 5e-5
    assert abs(peak.mu - 0.3954) <= 5e-5
    assert abs(model.mu(1.0) - 0.399) <= 5e-4
    fast = find_peak(model, 30.0)                # independent of speed
    assert (fast.slip, fast.mu) == (peak.slip, peak.mu)


# -- pseudo-static LuGre (8) against the distributed model --------------------------------------------

def stribeck(model, vr):
    """h(vr) as written in docs/MODEL.md, "Friction", times the road factor (independent of ``model.h``)."""
    return model.theta * (model.mu_c + (model.mu_s - model.mu_c) * math.exp(-math.sqrt(abs(vr) / model.v_s)))


def distributed_lugre(model, slip, speed, n, stretch=4.0):
    """mu = -F/Fn of the distributed LuGre model (Canudas de Wit et al. 2003) in steady state.

    The bristle deflection z(t, zeta) on the patch [0, L] obeys

        dz/dt = vr - sigma0 |vr| z / h(vr) - |r w| dz/dzeta,    z(t, 0) = 0 (leading edge),

    and the force per unit load (uniform load 1/L) is

        F/Fn = (1/L) int_0^L (sigma0 z + sigma1 zdot + sigma2 vr) dzeta,   zdot = vr - sigma0 |vr| z / h,

    with zdot the deflection rate of a bristle as it travels through the patch (the lumped LuGre
    bristle rate; in steady state it equals |r w| dz/dzeta). Braking: vr = -slip V, r w = (1 - slip) V;
    the plant's mu is -F/Fn.

    Method of lines on n cells of a stretched grid zeta = L (e^(k xi) - 1) / (e^k - 1), xi uniform in
    [0, 1]: the grid crowds at the leading edge, where the deflection builds up over 1/c =
    h / (sigma0 |eta|) (1.5 mm at slip 0.8). Second-order upwind differences in xi (first-order at the
    first node, whose O(dxi^2) local error keeps the global error second order), trapezoidal
    quadrature of the force in xi: the whole scheme is second order. It is marched in time from an
    undeformed patch (z = 0) with BDF (the exact Jacobian is the constant matrix A) over 20 patch
    transit times L / |r w| plus 40 bristle relaxation times h / (sigma0 |vr|).

    Returns mu and the steady-state residual max |dz/dt| / |vr| at the end of the march.
    """
    vr = -slip * speed
    c = (1.0 - slip) * speed                       # |r w|, the transport speed through the patch
    h = stribeck(model, vr)
    a = model.sigma0 * abs(vr) / h
    length = model.patch_length
    xi = np.linspace(0.0, 1.0, n + 1)
    dxi = 1.0 / n
    dzeta = length * stretch * np.exp(stretch * xi) / math.expm1(stretch)    # d zeta / d xi
    w = c / (dzeta[1:] * dxi)                      # transport coefficient at nodes 1..n
    main = -a - 1.5 * w
    main[0] = -a - w[0]                            # first-order upwind at node 1 (z0 = 0)
    A = diags([main, 2.0 * w[1:], -0.5 * w[2:]], [0, -1, -2], format="csc")
    b = np.full(n, vr)
    t_end = 20.0 * length / c + 40.0 / a
    sol = solve_ivp(lambda _t, z: A @ z + b, (0.0, t_end), np.zeros(n), method="BDF", jac=A,
                    rtol=1e-6, atol=1e-12)
    assert sol.success, sol.message
    residual = np.abs(A @ sol.y[:, -1] + b).max() / abs(vr)
    z = np.concatenate(([0.0], sol.y[:, -1]))
    q = (model.sigma0 * z + model.sigma1 * (vr - a * z) + model.sigma2 * vr) * dzeta
    force = (0.5 * (q[0] + q[-1]) + q[1:-1].sum()) * dxi / length
    return -force, residual


# (slip, speed, road): the Fig. 3 speed range ends 6 and 30 m/s, slips before, near and far past the
# peak, and each non-dry road preset.
DISTRIBUTED_CASES = [(s, v, "dry") for v in (6.0, 30.0) for s in (0.05, 0.2, 0.8)] + [
    (0.2, 18.0, "wet"), (0.1, 12.0, "snow"), (0.05, 30.0, "ice")]
GRIDS = (200, 400, 800)


@pytest.mark.parametrize("slip, speed, road", DISTRIBUTED_CASES)
def test_closed_form_is_the_steady_state_of_the_distributed_model(slip, speed, road):
    """The closed form of PseudoStaticLuGre.mu is the limit of the distributed model's steady state.

    Measured (n = 200, 400, 800): observed order 1.97-2.02, error at n = 800 at most 1.2e-5 (slip
    0.8 at 30 m/s, the thinnest leading-edge layer), Richardson-extrapolated error at most 1.6e-7.
    Asserted: every march reaches its steady state (residual < 1e-9); the error falls at the scheme's
    order 2 (observed order within 2 +- 0.1); the error at n = 800 is within the refinement's own
    error estimate |mu_800 - mu_400| / 3 (+25 % for the not quite asymptotic order), and below 2e-5;
    the extrapolated value agrees to 1e-6 (the O(n^-3) remainder, measured at most 1.6e-7).
    """
    model = lugre(road)
    closed = model.mu(slip, speed)
    mus = []
    for n in GRIDS:
        mu, residual = distributed_lugre(model, slip, speed, n)
        assert residual < 1e-9, f"n = {n}: not in steady state, residual {residual:.1e}"
        mus.append(mu)
    errors = [mu - closed for mu in mus]
    orders = [math.log2(abs(errors[i] / errors[i + 1])) for i in range(len(GRIDS) - 1)]
    assert all(abs(p - 2.0) <= 0.1 for p in orders), f"observed orders {orders}, errors {errors}"
    estimate = abs(mus[-1] - mus[-2]) / 3.0
    assert abs(errors[-1]) <= 1.25 * estimate
    assert abs(errors[-1]) <= 2e-5
    extrapolated = mus[-1] + (mus[-1] - mus[-2]) / 3.0
    assert abs(extrapolated - closed) <= 1e-6
    # braking sign convention: F opposes the wheel's motion relative to the road, mu_plant = -F/Fn > 0
    assert closed > 0.0 and mus[-1] > 0.0


# -- peaks of the LuGre family (Fig. 3) ---------------------------------------------------------------

def lugre_closed_form(model, slip, speed):
    """Formula (8) as corrected in docs/MODEL.md, "Friction": braking (vr = -slip V), vectorised over
    ``slip`` in (0, 1]."""
    vr = slip * speed                                     # |vr|
    h = model.theta * (model.mu_c + (model.mu_s - model.mu_c) * np.exp(-np.sqrt(vr / model.v_s)))
    with np.errstate(divide="ignore", invalid="ignore"):  # slip 1: |eta| = inf, handled by the where
        z = model.sigma0 * model.patch_length * (slip / (1.0 - slip)) / h
        gamma = 1.0 - model.sigma1 * vr / h
        bracket = np.where(slip >= 1.0, 1.0, 1.0 + gamma * np.expm1(-z) / z)
    return h * bracket + model.sigma2 * vr


def test_vectorised_closed_form_matches_the_model():
    """The brute-force reference below evaluates (8) independently of the plant code; it agrees."""
    slips = np.array([1e-4, 0.01, 0.05, 0.137, 0.3, 0.8, 0.999, 1.0])
    for road in ROADS:
        model = lugre(road)
        for v in (0.5, 6.0, 19.4, 30.0):
            expected = lugre_closed_form(model, slips, v)
            got = np.array([model.mu(s, v) for s in slips])
            np.testing.assert_allclose(got, expected, rtol=1e-13, atol=0.0)


@pytest.mark.parametrize("road", ROADS)
def test_peaks_are_local_maxima_that_move_to_lower_slip_with_speed(road):
    """Each peak is above its neighbours at +-1e-4 in slip; the peak slip falls as the speed rises
    (the model gives 0.266 at 6 m/s down to 0.138 at 30 m/s on a dry road); the table is reproducible."""
    model = lugre(road)
    table = peak_table(model, FIG3_SPEEDS)
    assert [p.speed for p in table] == list(FIG3_SPEEDS)
    for p in table:
        assert 0.0 < p.slip < 1.0
        assert p.mu == model.mu(p.slip, p.speed)
        assert p.mu > model.mu(p.slip - 1e-4, p.speed)
        assert p.mu > model.mu(p.slip + 1e-4, p.speed)
    slips = [p.slip for p in table]
    assert all(a > b for a, b in zip(slips, slips[1:])), slips
    assert peak_table(lugre(road), FIG3_SPEEDS) == table      # bit for bit: no hidden state


@pytest.mark.parametrize("road", ROADS)
def test_peaks_match_a_dense_grid(road):
    """find_peak (2001-point grid + golden section) against the first local maximum of (8) on a
    1e-6 slip grid: the slips agree to the grid spacing 1e-6, and no grid point beats find_peak's mu
    (1e-12 for rounding). On dry, wet and snow roads the curve has one maximum, so this is also the
    global maximum over (0, 1]. On ice it is not above 18 m/s: sigma2 vr is not scaled by the road
    factor, and mu(1) = h(V) + sigma2 V rises past the first peak (the model as specified)."""
    model = lugre(road)
    grid = np.arange(1, 1_000_001) * 1e-6
    for v in FIG3_SPEEDS:
        peak = find_peak(model, v)
        y = lugre_closed_form(model, grid, v)
        rising = y[1:] > y[:-1]
        k = int(np.argmax(~rising))                 # first index where the curve stops rising
        assert rising[:k].all() and k > 0
        assert abs(grid[k] - peak.slip) <= 1e-6
        assert peak.mu >= y[max(k - 1, 0):k + 2].max() - 1e-12
        if road != "ice":
            assert int(np.argmax(y)) == k


# -- symmetry, zero and road presets ------------------------------------------------------------------

MODELS = [IntecoPolynomial()] + [lugre(road) for road in ROADS]


@pytest.mark.parametrize("model", MODELS, ids=["inteco"] + [f"lugre-{r}" for r in ROADS])
def test_odd_in_slip_and_zero_at_zero_slip(model):
    """mu(-s) = -mu(s) exactly (the models evaluate |s| and restore the sign), mu(0) = 0, and a
    braking slip brakes (mu > 0). Not asserted below slip 1e-4: the Inteco fit (7) is slightly
    negative for 0 < slip < 6.95e-5, where w1 slip outweighs w4 slip^p / a (down to -7.9e-7)."""
    for v in (0.0, 0.3, 6.0, 19.44, 30.0):
        assert model.mu(0.0, v) == 0.0
        assert model.mu(-0.0, v) == 0.0
        for s in (1e-6, 1e-4, 1e-3, 0.05, 0.1875, 0.5, 1.0):
            assert model.mu(-s, v) == -model.mu(s, v)
            if s >= 1e-4:
                assert model.mu(s, v) > 0.0


def test_road_presets_lower_the_peaks():
    """Dry is the reference (factor 1); wet, snow and ice have factors in (0, 1), in that order, and
    their peaks are below the dry peak, in the same order, at every Fig. 3 speed."""
    assert ROAD_CONDITIONS["dry"] == 1.0
    factors = [ROAD_CONDITIONS[r] for r in ROADS]
    assert all(1.0 >= a > b > 0.0 for a, b in zip(factors, factors[1:]))
    tables = [peak_table(lugre(road), FIG3_SPEEDS) for road in ROADS]
    for peaks in zip(*tables):
        mus = [p.mu for p in peaks]
        assert all(a > b for a, b in zip(mus, mus[1:])), (peaks[0].speed, mus)


def test_make_friction_selects_the_model_and_road():
    assert isinstance(make_friction(resolve({})), IntecoPolynomial)
    model = make_friction(resolve({"friction_model": "lugre", "road": "snow", "sigma0": 200.0}))
    assert model == PseudoStaticLuGre(sigma0=200.0, theta=ROAD_CONDITIONS["snow"])


def test_interpolate_is_linear_between_and_clamped_outside():
    """The velocity-dependent reference table: linear between table speeds (by hand), clamped outside."""
    table = peak_table(lugre(), FIG3_SPEEDS)
    lo, hi = table[3], table[4]                       # 15 and 18 m/s
    mid = interpolate(table, 16.0)
    assert mid.slip == pytest.approx(lo.slip + (hi.slip - lo.slip) / 3.0, rel=1e-14)
    assert mid.mu == pytest.approx(lo.mu + (hi.mu - lo.mu) / 3.0, rel=1e-14)
    assert (interpolate(table, 1.0).slip, interpolate(table, 1.0).mu) == (table[0].slip, table[0].mu)
    assert (interpolate(table, 40.0).slip, interpolate(table, 40.0).mu) == (table[-1].slip, table[-1].mu)
    for p in table:
        assert (interpolate(table, p.speed).slip, interpolate(table, p.speed).mu) == (p.slip, p.mu)


# -- the figure ---------------------------------------------------------------------------------------

def test_plot_friction_writes_the_figure_and_returns_the_peaks(tmp_path):
    from cosim.figures import format_peak_table, plot_friction

    path = tmp_path / "friction.png"
    rows = plot_friction(path, road="wet")
    assert path.stat().st_size > 10_000 and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    inteco = find_peak(IntecoPolynomial(), 0.0)
    assert rows[0].model == "inteco" and (rows[0].slip, rows[0].mu) == (inteco.slip, inteco.mu)
    expected = peak_table(lugre("wet"), FIG3_SPEEDS)
    assert [(r.speed, r.slip, r.mu) for r in rows[1:]] == [(p.speed, p.slip, p.mu) for p in expected]
    text = format_peak_table(rows)
    assert len(text.splitlines()) == len(rows) + 2            # header, rule, one line a row
    assert "108.0" in text                                    # 30 m/s in km/h
