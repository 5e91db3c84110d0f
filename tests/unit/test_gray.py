"""The GM(1,1) gray predictor, equations (27)-(39) of Oniz, Kayacan, Kaynak 2009.

Expected values come from: the analytic GM(1,1) solution for exponential and constant sequences
(derived in the docstrings below), a hand computation of (31)-(36) for a four-sample window, and an
independent matrix implementation of (34)-(36) with numpy's least squares (:func:`reference_predict`).
"""
import math
import warnings

import numpy as np
import pytest

from controllers.gray import GrayPredictor, gm11_fit, gm11_predict, positive_shift


def reference_predict(samples, horizon):
    """(39) computed literally: AGO (29), background (31), B and Y (35)-(36), lstsq for (34)."""
    x0 = np.asarray(samples, dtype=float)
    x1 = np.cumsum(x0)
    z = 0.5 * (x1[1:] + x1[:-1])
    B = np.column_stack([-z, np.ones_like(z)])
    Y = x0[1:]
    (a, b), *_ = np.linalg.lstsq(B, Y, rcond=None)
    n = len(x0)
    return (x0[0] - b / a) * math.exp(-a * (n + horizon - 1)) * (1.0 - math.exp(a))


@pytest.mark.parametrize("c, alpha", [(0.3, 0.05), (2.0, -0.1), (1.5, 0.2), (0.7, 0.01)])
@pytest.mark.parametrize("n, H", [(5, 10), (4, 1), (8, 3)])
def test_exponential_sequence_is_fitted_exactly(c, alpha, n, H):
    """x0(k) = c r^k, r = e^alpha, k = 1..n satisfies (32) exactly with (analytic):

        a = -2 (r - 1) / (r + 1) = -2 tanh(alpha / 2),   b = 2 c r / (r + 1),

    so the least squares (34) returns these to rounding, and (39) becomes
    x0p(n + H) = c r^2 / (r - 1) (1 - e^a) e^(-a (n + H - 1)). Checked to 1e-12 relative.
    """
    xs = [c * math.exp(alpha * k) for k in range(1, n + 1)]
    r = math.exp(alpha)
    a_exact = -2.0 * (r - 1.0) / (r + 1.0)
    b_exact = 2.0 * c * r / (r + 1.0)
    a, b = gm11_fit(xs)
    assert a == pytest.approx(a_exact, rel=1e-12)
    assert b == pytest.approx(b_exact, rel=1e-12)
    # residual of the gray difference equation (32) is zero
    x1 = np.cumsum(xs)
    for k in range(1, n):
        z = 0.5 * (x1[k] + x1[k - 1])
        assert xs[k] + a * z - b == pytest.approx(0.0, abs=1e-12 * c)
    expected = c * r * r / (r - 1.0) * (1.0 - math.exp(a_exact)) * math.exp(-a_exact * (n + H - 1))
    # a floor below the data: no shift, the paper's GM(1,1) itself
    assert gm11_predict(xs, H, shift_floor=1e-9) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("alpha", [0.05, -0.05, 0.01, -0.2])
def test_exponential_prediction_bias_is_the_known_gm11_bias(alpha):
    """GM(1,1) is not exact for c e^(alpha k): e^(-a) = e^(2 tanh(alpha/2)) != e^alpha. Expanding the
    closed form above, the relative error of the H-step prediction against c e^(alpha (n+H)) is
    alpha^2/12 + (n+H-1) alpha^3/12 to leading order (analytic series); checked to 25 %, and that
    it is not zero (so the predictor really is the paper's GM(1,1), not an exact exponential fit)."""
    c, n, H = 0.4, 5, 10
    xs = [c * math.exp(alpha * k) for k in range(1, n + 1)]
    true = c * math.exp(alpha * (n + H))
    error = abs(gm11_predict(xs, H, shift_floor=1e-9) / true - 1.0)
    series = abs(alpha ** 2 / 12.0 + (n + H - 1) * alpha ** 3 / 12.0)
    assert error == pytest.approx(series, rel=0.25)


def test_hand_computed_short_sequence():
    """X0 = (1, 2, 3, 5), n = 4, by hand from (29), (31), (35), (36), (34):
    X1 = (1, 3, 6, 11); z(2..4) = (2, 4.5, 8.5); Y = (2, 3, 5);
    B^T B = [[2^2 + 4.5^2 + 8.5^2, -15], [-15, 3]] = [[96.5, -15], [-15, 3]], det = 289.5 - 225 = 64.5;
    B^T Y = [-(2*2 + 4.5*3 + 8.5*5), 2 + 3 + 5] = [-60, 10];
    a = (3 * -60 + 15 * 10) / 64.5 = -30 / 64.5,  b = (15 * -60 + 96.5 * 10) / 64.5 = 65 / 64.5.
    The minimum is 1 = the default floor, so no shift is applied."""
    xs = [1.0, 2.0, 3.0, 5.0]
    a_hand, b_hand = -30.0 / 64.5, 65.0 / 64.5
    a, b = gm11_fit(xs)
    assert a == pytest.approx(a_hand, rel=1e-13)
    assert b == pytest.approx(b_hand, rel=1e-13)
    assert positive_shift(xs, 1.0) == 0.0
    for H in (1, 3, 10):
        expected = (1.0 - b_hand / a_hand) * math.exp(-a_hand * (4 + H - 1)) * (1.0 - math.exp(a_hand))
        assert gm11_predict(xs, H) == pytest.approx(expected, rel=1e-12)
    # the fitted value at k = 2 from (38) with k = 1: (1 - b/a) e^-a (1 - e^a)
    fit2 = (1.0 - b_hand / a_hand) * math.exp(-a_hand) * (1.0 - math.exp(a_hand))
    assert fit2 == pytest.approx(2.0, abs=0.3)         # sanity: the model follows the data


@pytest.mark.parametrize("value, n", [(0.2, 5), (3.7, 6), (1.0, 4), (0.0, 5), (-0.35, 5)])
def test_constant_sequence_limit(value, n):
    """A constant window gives a = 0 (the a -> 0 limit of (39)): the prediction is the constant,
    to 1e-12, with no warning and no NaN (analytic: b = x0, (b - a x0) phi(0) e^0 = x0)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for H in (1, 10, 1000):
            p = gm11_predict([value] * n, H)
            assert math.isfinite(p)
            assert p == pytest.approx(value, abs=1e-12 * max(1.0, abs(value)))


def test_near_linear_data_small_a():
    """Data 1 + eps k with eps = 1e-13: a is of order 1e-13 (phi by its series), and the prediction
    is the linear extrapolation 1 + eps (n + H) to rounding (analytic limit for a -> 0)."""
    eps = 1e-13
    xs = [1.0 + eps * k for k in range(1, 6)]
    a, _ = gm11_fit(xs)
    assert abs(a) < 1e-11
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p = gm11_predict(xs, 10)
    assert p == pytest.approx(1.0 + eps * 15, abs=1e-14)


def test_horizon_against_independent_implementation():
    """The closed-form fit against the literal matrix form (34)-(36) on a positive window, for
    H = 1..20 (independent implementation, 1e-10 relative)."""
    xs = [1.20, 1.26, 1.31, 1.39, 1.45]
    previous = -math.inf
    for H in range(1, 21):
        p = gm11_predict(xs, H)
        assert p == pytest.approx(reference_predict(xs, H), rel=1e-10)
        assert p > previous                  # a growing window extrapolates further with H
        previous = p


def test_shift_rule_for_negative_data():
    """Window with negative values (noisy slip): min = -0.05 < floor 1, so the rule shifts by
    c = 1 - (-0.05) = 1.05, predicts with (39) and subtracts c (expected from the independent
    matrix implementation on the shifted data)."""
    xs = [-0.05, 0.02, -0.01, 0.04, 0.03]
    c = 1.0 - (-0.05)
    assert positive_shift(xs, 1.0) == pytest.approx(c)
    expected = reference_predict([x + c for x in xs], 10) - c
    assert gm11_predict(xs, 10) == pytest.approx(expected, rel=1e-10)
    # a floor of 0.5 shifts by 0.55 instead: a different (documented) prediction
    expected_05 = reference_predict([x + 0.55 for x in xs], 10) - 0.55
    assert gm11_predict(xs, 10, shift_floor=0.5) == pytest.approx(expected_05, rel=1e-10)


def test_data_at_or_above_floor_not_shifted():
    """Windows with min >= floor are the paper's unshifted GM(1,1)."""
    xs = [2.0, 2.5, 2.4, 3.1, 3.3]
    assert positive_shift(xs, 1.0) == 0.0
    assert gm11_predict(xs, 4) == pytest.approx(reference_predict(xs, 4), rel=1e-10)


def test_warm_up_returns_latest_sample():
    """Fewer than n samples (counting the new one): the prediction is the newest sample."""
    g = GrayPredictor(n=5, H=10)
    for x in (0.01, 0.05, 0.12, 0.18):
        assert g.predict(x) == x
        g.push(x)
    # the fifth sample completes the window: a real prediction (independent implementation, shifted)
    xs = [0.01, 0.05, 0.12, 0.18, 0.22]
    c = 1.0 - 0.01
    expected = reference_predict([x + c for x in xs], 10) - c
    assert g.predict(0.22) == pytest.approx(expected, rel=1e-10)
    assert g.predict(0.22) == g.predict(0.22)          # predict does not store
    assert len(g) == 4


def test_sliding_window_drops_oldest():
    """n = 4: the stored window is the last n - 1 = 3 pushes; the two large early samples are gone."""
    g = GrayPredictor(n=4, H=2)
    for x in (9.0, 9.0, 0.1, 0.2, 0.3):
        g.push(x)
    assert g.predict(0.4) == pytest.approx(gm11_predict([0.1, 0.2, 0.3, 0.4], 2), rel=1e-14)


@pytest.mark.parametrize("kwargs, name", [({"n": 3}, "n"), ({"n": 0}, "n"), ({"n": 4.5}, "n"),
                                          ({"H": 0}, "H"), ({"H": -2}, "H"),
                                          ({"shift_floor": 0.0}, "shift_floor"),
                                          ({"shift_floor": math.nan}, "shift_floor")])
def test_bad_parameters(kwargs, name):
    """n < 4 (27), H < 1 and a nonpositive floor raise ValueError naming the parameter and range."""
    with pytest.raises(ValueError, match=rf"^{name} = .*must be"):
        GrayPredictor(**kwargs)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_sample_rejected(bad):
    """Non-finite input raises ValueError (the interface contract of controllers/gray.py)."""
    g = GrayPredictor()
    with pytest.raises(ValueError, match="finite"):
        g.predict(bad)
    with pytest.raises(ValueError, match="finite"):
        g.push(bad)


def test_explosive_fit_falls_back_to_latest_sample():
    """A window that makes e^(-a (n+H-1)) overflow returns the newest sample, never inf/NaN."""
    xs = [1.0, 1.0, 1.0, 1.0, 1e6]
    p = gm11_predict(xs, 100000)
    assert p == 1e6
