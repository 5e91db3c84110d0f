"""The two-wheel Inteco ABS rig: equations (2)-(6) of the paper with Inteco's standstill regularisation.

States: w1, w2 [rad/s] (upper = car wheel, lower = road wheel), travelled distance s [m], the wheel
angles th1, th2 [rad] (for the encoder model) and, with the brake lag on, the brake torque M1 [N.m].

    J1 dw1/dt =  r1 Ft - d1 w1 - (M10 + TB) sgn(w1)                                   (2)
    J2 dw2/dt = -r2 Ft - d2 w2 - M20 sgn(w2)                                          (3)
    Ft = mu Fn,  Fn = (d1 w1 + (M10 + TB) sgn(w1) + Mg) / (L (sin phi - mu cos phi))  (4), (5)
    lambda = (r2 w2 - r1 w1) / (r2 w2)                                                (6)

Regularisation (Inteco's simulation model): sgn(w) = tanh(w / omega_eps); below the combined speed
|(r1 w1, r2 w2)| < v_eps the slip and the friction coefficient are both multiplied by
rho = (3 - 2q) q^2, q = |.| / v_eps, i.e. lambda = rho lambda_raw and mu = rho mu(lambda, V). The raw
slip divides by max(r2 w2, r1 w1), which equals (6) while braking and keeps lambda in [-1, 1]
otherwise; at standstill it is 0.

Integration: classical Runge-Kutta (RK4) with the brake torque held over the communication step and
a number of equal substeps chosen at the start of each step from the local rate |d(dw1/dt)/dw1|, so
that rate * substep <= ``rate_step``. See :meth:`Rig.substeps`; the choice is measured by
``benchmarks/integrator.py``.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

from . import parameters as _parameters
from .friction import FrictionModel, make_friction

#: Largest local rate times substep allowed (RK4 is stable up to 2.78; accuracy sets this value).
RATE_STEP = 0.5
#: Most substeps per communication step.
MAX_SUBSTEPS = 200
#: Smallest road factor the rig takes (LuGre divides by h, which must stay a normal number; the
#: smallest a road profile gives is ice x its smallest scale, 4.3e-5).
MIN_ROAD_FACTOR = 1e-5


class Rig:
    """The rig's dynamics and its fixed-step integrator.

    Parameters
    ----------
    params : mapping
        Parameter values by name (see :data:`plant.parameters.RIG_PARAMETERS`); missing ones take
        their default. Every value is checked; a bad one raises ``ValueError`` naming it.
    friction : FrictionModel, optional
        Overrides the model that ``params["friction_model"]`` selects.
    """

    def __init__(self, params: Mapping[str, Any] | None = None, friction: FrictionModel | None = None,
                 rate_step: float = RATE_STEP):
        p = _parameters.resolve(params)
        self.params = p
        self.friction = friction if friction is not None else make_friction(p)
        #: the road under the wheel, a factor on the parameters' road (:meth:`set_road` scales ``friction``)
        self.road_factor = 1.0
        self._mu = self.friction.fast() if hasattr(self.friction, "fast") else self.friction.mu
        self.rate_step = float(rate_step)
        self.r1, self.r2 = p["r1"], p["r2"]
        self.J1, self.J2 = p["J1"], p["J2"]
        self.d1, self.d2 = p["d1"], p["d2"]
        self.M10, self.M20, self.Mg, self.L = p["M10"], p["M20"], p["Mg"], p["L"]
        phi = math.radians(p["phi"])
        self.sin_phi, self.cos_phi = math.sin(phi), math.cos(phi)
        self.tb_max = p["brake_torque_max"]
        self.lag = p["brake_lag"]
        self.c31 = p["c31"]
        self.w_eps, self.v_eps = p["omega_eps"], p["v_eps"]
        self._slip_mu = self._make_slip_mu()
        self._rhs = self._make_rhs()
        self.mu_bound = self.friction.bound(max(p["v0"], 1.0))
        if self.sin_phi - self.mu_bound * self.cos_phi <= 0.0:
            limit = math.degrees(math.atan(self.mu_bound))
            raise ValueError(
                f"phi = {p['phi']:g} deg with friction up to mu = {self.mu_bound:.3f}: sin(phi) - mu cos(phi) "
                f"must stay > 0, so phi must be in ({limit:.2f}, 90) deg (or the friction lower)")
        w1 = p["v0"] / self.r1
        w2 = p["v0"] / self.r2
        #: state vector: w1, w2, s, th1, th2, M1
        self.state = [w1, w2, 0.0, 0.0, 0.0, 0.0]
        self.applied_torque = 0.0
        self.last_substeps = 0

    # -- the model --------------------------------------------------------------------------------
    # The right-hand side runs ~5 times per 1 ms step: it is built once as closures over local
    # constants (attribute lookups would cost about a third of it).
    def _make_slip_mu(self):
        r1, r2, v_eps, mu_of = self.r1, self.r2, self.v_eps, self._mu
        sqrt = math.sqrt

        def slip_mu(w1: float, w2: float) -> tuple[float, float]:
            vw = r1 * w1
            v = r2 * w2
            den = v if v >= vw else vw
            lam = (v - vw) / den if den > 0.0 else 0.0
            if lam > 1.0:
                lam = 1.0
            elif lam < -1.0:
                lam = -1.0
            # |(vw, v)| < v_eps needs both below v_eps: test that first and skip the sqrt
            if vw < v_eps and v < v_eps and (vw * vw + v * v) < v_eps * v_eps:
                q = sqrt(vw * vw + v * v) / v_eps
                rho = (3.0 - 2.0 * q) * q * q
                lam *= rho
                return lam, rho * mu_of(lam, v)
            return lam, mu_of(lam, v)
        return slip_mu

    def _make_rhs(self):
        slip_mu, tanh = self._slip_mu, math.tanh
        r1, r2, J1, J2, d1, d2 = self.r1, self.r2, self.J1, self.J2, self.d1, self.d2
        M10, M20, Mg, L, sin_phi, cos_phi = self.M10, self.M20, self.Mg, self.L, self.sin_phi, self.cos_phi
        w_eps, lag, c31 = self.w_eps, self.lag, self.c31

        def rhs(w1: float, w2: float, m1: float, tb_cmd: float) -> tuple[float, float, float]:
            tb = m1 if lag else tb_cmd
            mu = slip_mu(w1, w2)[1]
            den = L * (sin_phi - mu * cos_phi)
            if den <= 0.0:
                raise ArithmeticError(f"normal force undefined: sin(phi) - mu cos(phi) <= 0 at mu {mu:g}")
            mb = (M10 + tb) * tanh(w1 / w_eps)
            ft = mu * (d1 * w1 + mb + Mg) / den
            return ((r1 * ft - d1 * w1 - mb) / J1,
                    (-r2 * ft - d2 * w2 - M20 * tanh(w2 / w_eps)) / J2,
                    c31 * (tb_cmd - m1) if lag else 0.0)
        return rhs

    def set_road(self, factor: float) -> None:
        """Put the wheel on a road ``factor`` times the parameters' road (1: the parameters' own).

        The friction models are pseudo-static (no state of their own), so the new road acts at once:
        mu jumps to the new curve at the current slip and speed (docs/MODEL.md, "Roads that change").
        ``factor`` must be in [MIN_ROAD_FACTOR, 1]: mu grows with the road factor, so the check of
        (5) made for the parameters' road covers every road the input can give.
        """
        if not (math.isfinite(factor) and MIN_ROAD_FACTOR <= factor <= 1.0):
            raise ValueError(f"road_factor = {factor!r} is not allowed: must be a finite number in "
                             f"[{MIN_ROAD_FACTOR:g}, 1] (a factor on the road of the parameters)")
        if factor == self.road_factor:
            return
        friction = self.friction.scaled(factor)     # before anything changes (FrictionModel.scaled)
        self.road_factor = factor
        self._mu = friction.fast() if hasattr(friction, "fast") else friction.mu
        self._slip_mu = self._make_slip_mu()
        self._rhs = self._make_rhs()

    def slip_mu(self, w1: float, w2: float) -> tuple[float, float]:
        """Regularised slip and friction coefficient at wheel speeds ``w1``, ``w2``."""
        return self._slip_mu(w1, w2)

    def forces(self, w1: float, w2: float, tb: float) -> tuple[float, float, float, float]:
        """Slip, friction coefficient, normal force Fn [N] and friction force Ft [N]."""
        lam, mu = self._slip_mu(w1, w2)
        den = self.L * (self.sin_phi - mu * self.cos_phi)
        if den <= 0.0:
            raise ArithmeticError(f"normal force undefined: sin(phi) - mu cos(phi) = {den / self.L:g} <= 0 "
                                  f"at slip {lam:g}, mu {mu:g}")
        fn = (self.d1 * w1 + (self.M10 + tb) * math.tanh(w1 / self.w_eps) + self.Mg) / den
        return lam, mu, fn, mu * fn

    def derivatives(self, w1: float, w2: float, m1: float, tb_cmd: float) -> tuple[float, float, float]:
        """dw1/dt, dw2/dt and dM1/dt at wheel speeds ``w1``, ``w2``, lag state ``m1``, command ``tb_cmd``.

        Without the brake lag the applied torque is ``tb_cmd`` and dM1/dt = 0.
        """
        return self._rhs(w1, w2, m1, tb_cmd)

    # -- integration ------------------------------------------------------------------------------
    def clamp(self, brake_torque: float) -> float:
        """The brake command the rig applies: ``brake_torque`` clamped to [0, brake_torque_max].

        NaN or inf raise ``ValueError``: there is no safe torque to substitute.
        """
        if not math.isfinite(brake_torque):
            raise ValueError(f"brake_torque = {brake_torque!r} is not allowed: must be a finite number "
                             f"(values outside [0, {self.tb_max:g}] N.m are clamped)")
        return min(max(brake_torque, 0.0), self.tb_max)

    def substeps(self, step: float, tb: float, dw1: float) -> int:
        """Substeps for one communication step, from the local rate at the current state.

        The rate is |d(dw1/dt)/dw1|, measured by a forward difference (the car wheel's speed is the
        fast state: J1 < J2 and it carries the brake), plus c31 with the brake lag on. ``dw1`` is
        dw1/dt at the current state.
        """
        w1, w2, m1 = self.state[0], self.state[1], self.state[5]
        dw = 1e-6 * max(abs(w1), self.w_eps)
        rate = abs(self._rhs(w1 + dw, w2, m1, tb)[0] - dw1) / dw
        if self.lag:
            rate += self.c31
        return min(MAX_SUBSTEPS, max(1, math.ceil(rate * step / self.rate_step)))

    def advance(self, brake_torque: float, step: float) -> None:
        """Integrate one communication step of length ``step`` [s] with the brake command held."""
        tb = self.clamp(brake_torque)
        w1, w2, s, th1, th2, m1 = self.state
        f = self._rhs
        a1, b1, c1 = f(w1, w2, m1, tb)
        n = self.substeps(step, tb, a1)
        r2 = self.r2
        h = step / n
        hh = 0.5 * h
        for i in range(n):
            if i:
                a1, b1, c1 = f(w1, w2, m1, tb)
            w1b, w2b = w1 + hh * a1, w2 + hh * b1
            a2, b2, c2 = f(w1b, w2b, m1 + hh * c1, tb)
            w1c, w2c = w1 + hh * a2, w2 + hh * b2
            a3, b3, c3 = f(w1c, w2c, m1 + hh * c2, tb)
            w1d, w2d = w1 + h * a3, w2 + h * b3
            a4, b4, c4 = f(w1d, w2d, m1 + h * c3, tb)
            h6 = h / 6.0
            # the angles and the distance are integrals of the speeds: the same RK4 weights
            th1 += h6 * (w1 + 2.0 * (w1b + w1c) + w1d)
            dth2 = h6 * (w2 + 2.0 * (w2b + w2c) + w2d)
            th2 += dth2
            s += r2 * dth2
            w1 += h6 * (a1 + 2.0 * (a2 + a3) + a4)
            w2 += h6 * (b1 + 2.0 * (b2 + b3) + b4)
            m1 += h6 * (c1 + 2.0 * (c2 + c3) + c4)
        if not (math.isfinite(w1) and math.isfinite(w2) and math.isfinite(m1)):
            raise ArithmeticError(f"the rig state became non-finite (w1 = {w1}, w2 = {w2}); "
                                  f"last brake torque {tb:g} N.m")
        self.state = [w1, w2, s, th1, th2, m1]
        self.applied_torque = m1 if self.lag else tb
        self.last_substeps = n
