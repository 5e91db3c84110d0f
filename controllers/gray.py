"""The gray predictor GM(1,1), equations (27)-(39) of the paper.

From a window X0 = (x0(1), ..., x0(n)), n >= 4 (27), the accumulated sequence (28)-(29)
x1(k) = x0(1) + ... + x0(k) and its background values (31) z(k) = (x1(k) + x1(k-1)) / 2, the
gray difference equation (32) x0(k) + a z(k) = b is fitted by least squares (34)-(36) over
k = 2..n, and the whitened solution (37)-(38) gives the prediction H steps past the last sample (39):

    x0p(n + H) = (x0(1) - b/a) e^(-a (n + H - 1)) (1 - e^a).

Conventions of this implementation (the paper leaves them open):

* **Least squares in closed form.** (34) is the 2 x 2 normal equation of a straight-line fit of
  x0(k) against -z(k); it is solved with centred sums, a = -S_zx / S_zz, b = mean(x0) + a mean(z),
  which is the same solution without forming (B^T B)^-1. S_zz > 0 always: the background values
  strictly increase for a positive sequence.
* **No division by a.** (39) is evaluated as (b - a x0(1)) phi(a) e^(-a (n + H - 1)) with
  phi(a) = (e^a - 1) / a = expm1(a) / a, and phi by its Taylor series for |a| < 1e-8. This is
  algebraically (39) and exact in the limit a -> 0: a constant window gives a = 0, b = x0 and the
  prediction equals the constant.
* **Shift rule.** The model needs a positive sequence (27); measured slip touches zero and goes
  negative with noise. If the window's minimum is below ``shift_floor`` (default 1), the whole window
  is shifted up by c = shift_floor - min, predicted, and the prediction shifted back by c. Windows
  already at or above the floor are not shifted (the paper's GM(1,1)). The shift depends
  continuously on the data, so the prediction does too. A floor that is large against the signal's
  variation also makes the fit nearly linear (a -> 0), which keeps a 10-step extrapolation of a
  slip near zero from exploding exponentially.
* **Warm-up.** While fewer than n samples exist the prediction is the latest sample.
* **Overflow.** If the prediction is not finite (an explosive fit on absurd data), the latest
  sample is returned instead; non-finite *input* raises ``ValueError``.

Note: GM(1,1) is *not* exact for a pure exponential x0(k) = c r^k. Equation (32) then holds exactly,
with a = -2 (r - 1) / (r + 1) = -2 tanh(alpha / 2) for r = e^alpha, but the whitened solution grows
like e^(-a) per step, not r: the prediction has a relative error of about
alpha^2 / 12 + (n + H - 1) alpha^3 / 12.
The tests check the GM(1,1) closed form for this case, not the exponential itself.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Sequence

from .base import Controller

__all__ = ["gm11_fit", "gm11_predict", "GrayPredictor", "positive_shift"]

#: Below this |a|, phi(a) = expm1(a) / a is taken from its series (error < a^3 / 24 < 1e-24).
_SERIES_A = 1e-8


def _phi(a: float) -> float:
    """(e^a - 1) / a, exact at a = 0 (value 1)."""
    if -_SERIES_A < a < _SERIES_A:
        return 1.0 + a * (0.5 + a / 6.0)
    return math.expm1(a) / a


def positive_shift(samples: Sequence[float], shift_floor: float = 1.0) -> float:
    """The constant c >= 0 added to the window before the fit: shift_floor - min(samples), or 0."""
    lowest = min(samples)
    return shift_floor - lowest if lowest < shift_floor else 0.0


def gm11_fit(samples: Sequence[float], shift: float = 0.0) -> tuple[float, float]:
    """The GM(1,1) parameters (a, b) of (34) for the window ``samples`` + ``shift``.

    Parameters
    ----------
    samples : sequence of float
        x0(1), ..., x0(n), n >= 2 (the paper requires n >= 4 (27)).
    shift : float
        Added to every sample before the fit (see :func:`positive_shift`).

    Returns
    -------
    a, b : float
        Development coefficient and gray action quantity of (32): x0(k) + a z(k) = b.
    """
    m = len(samples) - 1
    first = samples[0] + shift                  # x0(1) = x1(1), (29)
    # pass 1: means of z(k) (31) and x0(k) over k = 2..n
    x1 = first
    sz = sx = 0.0
    it = iter(samples)
    next(it)
    for x in it:
        x += shift
        sz += x1 + 0.5 * x                      # z(k) = (x1(k-1) + x1(k)) / 2 = x1(k-1) + x0(k) / 2
        x1 += x
        sx += x
    zm = sz / m
    xm = sx / m
    # pass 2: the normal equations of (34) in centred form (no cancellation of large sums)
    x1 = first
    s_zz = s_zx = 0.0
    it = iter(samples)
    next(it)
    for x in it:
        x += shift
        dz = x1 + 0.5 * x - zm
        x1 += x
        s_zz += dz * dz
        s_zx += dz * (x - xm)
    if not s_zz > 0.0:
        # only reachable for a window that is not positive (no shift applied): the background values
        # do not increase and (34) is singular; the flat model a = 0 fits the mean
        return 0.0, xm
    a = -s_zx / s_zz
    return a, xm + a * zm


def gm11_predict(samples: Sequence[float], horizon: int, shift_floor: float = 1.0) -> float:
    """x0p(n + H) of (39) from the window ``samples`` (n = len(samples) >= 2, here unchecked).

    The window is shifted by :func:`positive_shift` before the fit and the prediction shifted back.
    Returns the last sample if the prediction is not finite.
    """
    shift = positive_shift(samples, shift_floor)
    a, b = gm11_fit(samples, shift)
    n = len(samples)
    first = samples[0] + shift
    try:
        # (39) = (x0(1) - b/a) e^(-a(n+H-1)) (1 - e^a), written without dividing by a
        value = (b - a * first) * _phi(a) * math.exp(-a * (n + horizon - 1)) - shift
    except OverflowError:
        return samples[-1]
    return value if math.isfinite(value) else samples[-1]


class GrayPredictor:
    """A sliding-window GM(1,1) predictor: the prediction H samples past the newest sample.

    Parameters
    ----------
    n : int
        Window length, n >= 4 (27); the paper uses 5.
    H : int
        Horizon in samples, H >= 1; the paper uses 10.
    shift_floor : float
        Shift rule of :func:`positive_shift`, > 0.

    ``predict(x)`` is the prediction with ``x`` as the newest sample, without storing it;
    ``push(x)`` stores it. While fewer than n samples exist (counting ``x``), the prediction is ``x``.
    """

    def __init__(self, n: int = 5, H: int = 10, shift_floor: float = 1.0):
        if isinstance(n, bool) or not isinstance(n, int) and not (isinstance(n, float) and n.is_integer()):
            raise ValueError(f"n = {n!r} is not allowed: must be an integer in [4, inf)")
        if not n >= 4:
            raise ValueError(f"n = {n!r} is not allowed: must be an integer in [4, inf) (GM(1,1) needs n >= 4, (27))")
        if isinstance(H, bool) or not isinstance(H, int) and not (isinstance(H, float) and H.is_integer()):
            raise ValueError(f"H = {H!r} is not allowed: must be an integer in [1, inf)")
        if not H >= 1:
            raise ValueError(f"H = {H!r} is not allowed: must be an integer in [1, inf)")
        if not (math.isfinite(shift_floor) and shift_floor > 0.0):
            raise ValueError(f"shift_floor = {shift_floor!r} is not allowed: must be a finite number in (0, inf)")
        self.n, self.H, self.shift_floor = int(n), int(H), float(shift_floor)
        self._window: deque[float] = deque(maxlen=self.n - 1)     # the n - 1 newest stored samples

    def __len__(self) -> int:
        return len(self._window)

    def reset(self) -> None:
        """Forget every stored sample (back to warm-up)."""
        self._window.clear()

    @staticmethod
    def _check(x: float) -> float:
        if not math.isfinite(x):
            raise ValueError(f"gray predictor sample = {x!r} is not allowed: must be a finite number")
        return x

    def predict(self, x: float) -> float:
        """The GM(1,1) prediction H samples past ``x``, the newest sample (not stored)."""
        self._check(x)
        window = self._window
        if len(window) < self.n - 1:
            return x                                               # warm-up
        samples = list(window)
        samples.append(x)
        return gm11_predict(samples, self.H, self.shift_floor)

    def push(self, x: float) -> None:
        """Store ``x`` as the newest sample (the oldest beyond the window is dropped)."""
        self._window.append(self._check(x))


class GrayPrediction(Controller):
    """What the gray controllers (GPID, GSMC) add to their base law: a GM(1,1) predictor of the slip.

    Mixed in before the base controller: builds the predictor from the parameters ``n``, ``H`` and
    ``shift_floor``, predicts lambda^(k+H) from the committed samples plus the current one (setting
    the diagnostic ``slip_predicted``), and stores the current slip when the state is committed.

    With ``predict_reference`` true (the paper's introduction: the predictor "estimates" the slip and
    the reference; its equations forecast only the slip) a second predictor with the same n, H and
    shift_floor forecasts the reference slip lambda_R^(k+H), and the law uses it wherever it compares
    the forecast slip with the reference. A constant reference forecasts to itself (a = 0 in (34));
    the velocity-dependent one rises as the car slows, so its forecast runs ahead of it.
    """

    def __init__(self, params=None):
        super().__init__(params)
        p = self.params
        self.predictor = GrayPredictor(p["n"], p["H"], p["shift_floor"])
        self.reference_predictor = (GrayPredictor(p["n"], p["H"], p["shift_floor"])
                                    if p["predict_reference"] else None)

    def _predict(self, slip: float) -> float:
        predicted = self.predictor.predict(slip)
        self.slip_predicted = predicted
        return predicted

    def _predict_reference(self, slip_ref: float) -> float:
        """The reference the forecast slip is compared with: lambda_R, or its forecast (predict_reference)."""
        if self.reference_predictor is None:
            return slip_ref
        return self.reference_predictor.predict(slip_ref)

    def _advance(self) -> None:
        super()._advance()
        inputs = self._inputs
        assert inputs is not None            # commit() evaluates before it advances
        self.predictor.push(inputs[0])
        if self.reference_predictor is not None:
            self.reference_predictor.push(inputs[1])
