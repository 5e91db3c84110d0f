"""Tyre/road friction models behind one interface: ``mu(slip, speed)``.

Both models return the friction coefficient that brakes the car for a positive (braking) slip and
are odd in the slip, so that a wheel that runs slightly faster than the road is pushed back.

* :class:`IntecoPolynomial` - the rig maker's fit, formula (7) of the paper, independent of speed.
* :class:`PseudoStaticLuGre` - the steady state of the distributed LuGre tyre model, formula (8)
  corrected as derived in :func:`PseudoStaticLuGre.mu` (uniform load over the contact patch).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Iterable, Mapping, Protocol, Sequence

#: Road conditions as a factor on h(vr) of the LuGre model. Dry is Canudas de Wit's passenger tyre on
#: dry asphalt (1). The other factors are the ratio of each surface's peak adhesion to dry asphalt's
#: in Burckhardt's tyre model (dry asphalt 1.17, wet asphalt 0.80, snow 0.19, ice 0.05), a standard
#: table of road surfaces (Burckhardt 1993, quoted in Kiencke and Nielsen, Automotive Control Systems).
ROAD_CONDITIONS: dict[str, float] = {
    "dry": 1.0,
    "wet": round(0.80 / 1.17, 3),
    "snow": round(0.19 / 1.17, 3),
    "ice": round(0.05 / 1.17, 3),
}


class FrictionModel(Protocol):
    """What the rig needs from a friction model."""

    def mu(self, slip: float, speed: float) -> float:
        """Friction coefficient at wheel slip ``slip`` [-] and car speed ``speed`` [m/s]."""

    def bound(self, speed_max: float) -> float:
        """An upper bound of ``mu`` over slip in [-1, 1] and speed in [0, speed_max]."""

    def fast(self):
        """A function equal to ``mu``, as fast as the model can make it."""

    def scaled(self, factor: float) -> "FrictionModel":
        """The same model on a road whose factor is ``factor`` times this one's (docs/MODEL.md,
        "Roads that change"); ``scaled(1.0)`` is ``self``."""


@dataclass(frozen=True)
class IntecoPolynomial:
    """Formula (7): mu = w4 lambda^p / (a + lambda^p) + w3 lambda^3 + w2 lambda^2 + w1 lambda.

    Coefficients from Inteco's fit of measurements on the rig (its manual and simulation model; see
    docs/MODEL.md, "Friction"). Peak
    mu = 0.3954 at lambda = 0.1875; mu(1) = 0.3992. ``scale`` multiplies the whole curve: the road
    factor of another surface than the rig's drum (1, the fit itself).
    """

    w1: float = -0.04240011450454
    w2: float = 0.00000000029375
    w3: float = 0.03508217905067
    w4: float = 0.40662691102315
    a: float = 0.00025724985785
    p: float = 2.09945271667129
    scale: float = 1.0

    def mu(self, slip: float, speed: float = 0.0) -> float:
        lam = slip if slip >= 0.0 else -slip
        lp = lam ** self.p
        value = self.w4 * lp / (self.a + lp) + ((self.w3 * lam + self.w2) * lam + self.w1) * lam
        if self.scale != 1.0:
            value *= self.scale
        return value if slip >= 0.0 else -value

    def scaled(self, factor: float) -> "IntecoPolynomial":
        return self if factor == 1.0 else replace(self, scale=self.scale * factor)

    def bound(self, speed_max: float = 0.0) -> float:
        return max(abs(self.mu(i / 1000.0)) for i in range(1001))

    def fast(self):
        """``mu`` as a closure over local constants (the rig evaluates it ~5 times per step)."""
        if self.scale != 1.0:
            return self.mu
        w1, w2, w3, w4, a, p = self.w1, self.w2, self.w3, self.w4, self.a, self.p

        def mu(slip: float, speed: float = 0.0) -> float:
            if slip >= 0.0:
                lp = slip ** p
                return w4 * lp / (a + lp) + ((w3 * slip + w2) * slip + w1) * slip
            lam = -slip
            lp = lam ** p
            return -(w4 * lp / (a + lp) + ((w3 * lam + w2) * lam + w1) * lam)
        return mu


@dataclass(frozen=True)
class PseudoStaticLuGre:
    """Steady state of the distributed LuGre tyre/road model, uniform normal load over the patch.

    With the relative speed vr = r w - V = -lambda V (negative when braking),
    eta = vr / (r w) = lambda / (lambda - 1) and h(vr) = theta (mu_c + (mu_s - mu_c) exp(-|vr/v_s|^(1/2))),

        mu_LuGre = sgn(vr) h [1 + gamma (exp(-Z) - 1) / Z] + sigma2 vr,
        Z = sigma0 L |eta| / h,    gamma = 1 - sigma1 |vr| / h.

    Derivation: the bristle deflection along the patch obeys |r w| dz/dzeta = vr - sigma0 |vr| z / h,
    z(0) = 0, so z(zeta) = sgn(vr) (h / sigma0) (1 - exp(-sigma0 |eta| zeta / h)). The force per unit
    load is the patch mean of sigma0 z + sigma1 dz/dt + sigma2 vr with dz/dt = vr - sigma0 |vr| z / h;
    averaging gives the formula above. (The paper prints a factor 2 and a gamma that are not
    dimensionally consistent.) This method returns -mu_LuGre, the coefficient that brakes the car.
    ``theta`` is the road factor of :data:`ROAD_CONDITIONS`.
    """

    sigma0: float = 181.54
    sigma1: float = 0.7
    sigma2: float = 0.0018
    mu_c: float = 0.8
    mu_s: float = 1.55
    v_s: float = 6.57
    patch_length: float = 0.25
    theta: float = 1.0

    def h(self, vr: float) -> float:
        """The Stribeck curve h(vr), scaled by the road factor."""
        return self.theta * (self.mu_c + (self.mu_s - self.mu_c) * math.exp(-math.sqrt(abs(vr) / self.v_s)))

    def mu(self, slip: float, speed: float) -> float:
        lam = slip if slip >= 0.0 else -slip
        speed = abs(speed)
        vr = lam * speed                      # |vr|
        h = self.h(vr)
        if lam >= 1.0:                        # locked wheel: eta -> -inf, Z -> inf
            bracket = 1.0
        else:
            z = self.sigma0 * self.patch_length * lam / ((1.0 - lam) * h)
            gamma = 1.0 - self.sigma1 * vr / h
            e = math.expm1(-z) / z if z > 1e-12 else -1.0 + 0.5 * z
            bracket = 1.0 + gamma * e
        value = h * bracket + self.sigma2 * vr
        return value if slip >= 0.0 else -value

    def fast(self):
        """``mu`` itself (the LuGre formula is dominated by its exp and sqrt calls)."""
        return self.mu

    def scaled(self, factor: float) -> "PseudoStaticLuGre":
        return self if factor == 1.0 else replace(self, theta=self.theta * factor)

    def bound(self, speed_max: float) -> float:
        speeds = [speed_max * j / 20.0 for j in range(21)]
        grid = max(abs(self.mu(i / 400.0, v)) for i in range(401) for v in speeds)
        # a 5 % margin covers what the grid can miss between its points
        return 1.05 * grid


@dataclass(frozen=True)
class Peak:
    """The first local maximum of mu over slip at one speed."""

    speed: float
    slip: float
    mu: float


def golden_max(f, lo: float, hi: float, tol: float = 1e-10) -> float:
    """The maximum of a unimodal ``f`` on [lo, hi] by golden-section search, to ``tol``: the midpoint
    of the last bracket."""
    inv = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - inv * (b - a), a + inv * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tol:
        if fc > fd:
            b, d, fd = d, c, fc
            c = b - inv * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + inv * (b - a)
            fd = f(d)
    return 0.5 * (a + b)


def find_peak(model: FrictionModel, speed: float, points: int = 2001) -> Peak:
    """The first local maximum of ``model.mu(., speed)`` on slip (0, 1].

    A grid of ``points`` slips locates it; golden-section search refines it to 1e-10 in slip. When
    the curve rises all the way to slip 1, the peak is at 1.
    """
    values = [model.mu(i / (points - 1), speed) for i in range(points)]
    k = next((i for i in range(1, points - 1) if values[i] >= values[i - 1] and values[i] > values[i + 1]),
             points - 1)
    if k == points - 1:
        return Peak(speed, 1.0, values[-1])
    lam = golden_max(lambda x: model.mu(x, speed), (k - 1) / (points - 1), (k + 1) / (points - 1))
    return Peak(speed, lam, model.mu(lam, speed))


def peak_table(model: FrictionModel, speeds: Iterable[float]) -> list[Peak]:
    """Peaks (lambda*, mu*) of ``model`` at each speed, as used for the velocity-dependent reference."""
    return [find_peak(model, v) for v in speeds]


#: The speeds of the paper's Fig. 3 and of its reference-slip table [m/s].
FIG3_SPEEDS: tuple[float, ...] = tuple(float(v) for v in range(6, 31, 3))


def make_friction(params: Mapping[str, Any]) -> FrictionModel:
    """The friction model that the parameter set ``params`` selects (see ``plant.parameters``): the
    Inteco curve scaled by the road's factor, or LuGre with the road's factor on h."""
    if params["friction_model"] == "inteco":
        return IntecoPolynomial().scaled(ROAD_CONDITIONS[params["road"]])
    return PseudoStaticLuGre(
        sigma0=params["sigma0"], sigma1=params["sigma1"], sigma2=params["sigma2"],
        mu_c=params["mu_c"], mu_s=params["mu_s"], v_s=params["v_s"],
        patch_length=params["patch_length"], theta=ROAD_CONDITIONS[params["road"]],
    )


def interpolate(table: Sequence[Peak], speed: float) -> Peak:
    """Linear interpolation in a peak table sorted by speed, clamped outside its range."""
    if speed <= table[0].speed:
        return Peak(speed, table[0].slip, table[0].mu)
    if speed >= table[-1].speed:
        return Peak(speed, table[-1].slip, table[-1].mu)
    lo, hi = 0, len(table) - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if table[mid].speed <= speed:
            lo = mid
        else:
            hi = mid
    a, b = table[lo], table[hi]
    w = (speed - a.speed) / (b.speed - a.speed)
    return Peak(speed, a.slip + w * (b.slip - a.slip), a.mu + w * (b.mu - a.mu))
