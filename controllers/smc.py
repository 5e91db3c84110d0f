"""Sliding-mode (SMC) and gray sliding-mode (GSMC) wheel-slip controllers, paper sections III-IV.

Sliding variable: SMC s = lambda - lambda_R (9); GSMC s = e + e_p (40) with e = lambda - lambda_R
and e_p = lambda_p - lambda_R, lambda_p the GM(1,1) prediction lambda^(k+H) (39) (with
``predict_reference`` on, e_p = lambda_p - lambda_Rp, lambda_Rp the reference forecast the same way;
see :mod:`controllers.gray`) (the sign of e_p is taken so that both terms measure the same error; the paper's text writes lambda_R - lambda_p, which
would cancel e at steady state and leave no sliding variable).

Brake torque (22) with the boundary layer of section III:

    TB = TB_eq - TB_h s / (|s| + delta)                          (delta = 0: sgn(s))

* **Equivalent torque (19).** With the estimate F^t = mu^(lambda) F^n of the friction force, from
  the controller's own nominal model (:class:`NominalModel`),

      TB_eq = (F^t r1 - d1 w1 - M10) + k (F^t r2 + d2 w2 + M20),     k = w1 J1 / (w2 J2).

  F^n of (5) contains the brake torque itself: F^t = c (N0 + TB) with c = mu^ / (L (sin phi -
  mu^ cos phi)) and N0 = d1 w1 + M10 + Mg (sgn(w1) = 1 while braking). (19) is therefore linear in
  TB_eq and is solved exactly, not with the previous torque:

      TB_eq = (A c N0 - d1 w1 - M10 + k (d2 w2 + M20)) / (1 - A c),   A = r1 + k r2.

  On the nominal model this torque makes dlambda/dt of (16) exactly zero. (With Fn depending on TB,
  dlambda/dt = r1 (1 - A c) (TB - TB_eq) / (w2 r2 J1): the reaching rate of the switching term is
  the paper's times 1 - A c, about 0.82 at lambda = 0.2.)

  The other reading, ``equivalent_torque = "explicit"``: (19) as the paper writes it, explicit in
  the estimate F^t, with F^n of (5) taken at the brake torque of the previous sample TB_prev (the
  controller's own last output; 0 before the first):

      TB_eq = A c (N0 + TB_prev) - d1 w1 - M10 + k (d2 w2 + M20).

  It differs from the exact solution by A c (TB_prev - TB_eq) and needs no 1 - A c > 0. Where the
  torque changes slowly (TB_prev ~ TB) the law TB = TB_eq,explicit - TB_h sw gives
  TB - TB_eq = -TB_h sw / (1 - A c): the explicit form undoes the factor 1 - A c of the reaching rate.
* **Switching torque (24) with (26) taken with equality.** TB_h = (w2 r2 J1 / r1)(F + eta),
  F = r1 (w2 r1 J2 + w1 r2 J1) / (w2^2 r2 J1 J2) |Ft - F^t|max, evaluated in the equal form
  TB_h = (A |Ft - F^t|max) + w2 r2 J1 eta / r1, which divides by w2 only through k.
  ``force_error_bound`` = |Ft - F^t|max defaults to 0.01 N: the nominal model is the plant's by
  default, and the rig's two documented parameter sets (manual, model file) differ by at most 0.0030 N
  in Ft (see :data:`controllers.parameters.FORCE_ERROR_BOUND`).
* **Guards.** omega2 <= 0 (no car speed: k and the slip undefined) and 1 - A c <= 0 give the
  documented safe output of :mod:`controllers.base`: full brake torque, ``abs_active`` False. No
  division by zero, no NaN. 1 - A c <= 0 means the lever is self-energising: through (5) one more
  N.m of brake torque raises the friction torque (r1 + k r2) dFt/dTB by more than one N.m, so the
  brake torque no longer raises the slip and no equivalent torque exists. With the Inteco friction
  (mu <= 0.40) A c is about 0.18; with the dry-road LuGre friction (mu ~ 1.25) on the rig's
  geometry it exceeds 1 for slips of about 0.08-0.35 at 6-19 m/s (wet road: A c <= 0.61).
"""
from __future__ import annotations

import math
from typing import Any, Mapping

from plant.friction import make_friction

from .base import Controller
from .gray import GrayPrediction
from .parameters import GSMC_PARAMETERS, SMC_PARAMETERS

__all__ = ["NominalModel", "SMC", "GraySMC"]

#: Speed up to which the nominal friction is bounded when the nominal geometry is checked [m/s]:
#: the top of the Fig. 3 speed range (above the paper's 70 km/h). Beyond it the runtime guard of
#: :meth:`NominalModel.torques` still prevents any division by a nonpositive sin(phi) - mu cos(phi).
_SPEED_MAX = 30.0


class NominalModel:
    """The controller's nominal model of the rig: equations (5), (7)/(8), (19), (24), (26).

    Parameters
    ----------
    params : mapping
        Resolved values of :data:`controllers.parameters.NOMINAL` (r1 r2 J1 J2 d1 d2 M10 M20 Mg L
        phi[deg], friction_model, road and the LuGre parameters).

    Raises ``ValueError`` if sin(phi) - mu cos(phi) can reach 0 with the nominal friction, naming phi
    and its allowed range (as the plant does).
    """

    def __init__(self, params: Mapping[str, Any]):
        p = params
        self.r1, self.r2, self.J1, self.J2 = p["r1"], p["r2"], p["J1"], p["J2"]
        self.d1, self.d2, self.M10, self.M20 = p["d1"], p["d2"], p["M10"], p["M20"]
        self.Mg, self.L = p["Mg"], p["L"]
        phi = math.radians(p["phi"])
        self.sin_phi, self.cos_phi = math.sin(phi), math.cos(phi)
        self.friction = make_friction(p)
        self._mu = self.friction.mu
        self.mu_bound = self.friction.bound(_SPEED_MAX)
        if self.sin_phi - self.mu_bound * self.cos_phi <= 0.0:
            limit = math.degrees(math.atan(self.mu_bound))
            raise ValueError(
                f"phi = {p['phi']:g} deg with nominal friction up to mu = {self.mu_bound:.3f}: sin(phi) - mu cos(phi) "
                f"must stay > 0, so phi must be in ({limit:.2f}, 90) deg (or the nominal friction lower)")
        self._j12 = self.J1 / self.J2
        self._h_gain = self.r2 * self.J1 / self.r1            # w2 r2 J1 / r1 per unit w2, (24)

    def mu(self, slip: float, vehicle_speed: float) -> float:
        """mu^(lambda, V) of the nominal friction, with the slip clamped to [-1, 1]."""
        lam = -1.0 if slip < -1.0 else (1.0 if slip > 1.0 else slip)
        return self._mu(lam, vehicle_speed)

    def torques(self, slip: float, omega1: float, omega2: float, vehicle_speed: float, eta: float,
                force_error_bound: float, previous_torque: float | None = None) -> tuple[float, float] | None:
        """(TB_eq of (19), TB_h of (24)-(26)) [N.m], or None where the law is undefined.

        TB_eq solves (19) with F^t = mu^ F^n, F^n from (5) at TB = TB_eq (module docstring); with
        ``previous_torque`` given, (19) is evaluated explicitly with F^n at that torque instead.
        TB_h = A |Ft - F^t|max + w2 r2 J1 eta / r1. None if omega2 <= 0 or (exact form) 1 - A c <= 0.
        """
        if not omega2 > 0.0:
            return None
        mu = self.mu(slip, vehicle_speed)
        den_n = self.L * (self.sin_phi - mu * self.cos_phi)     # (5); > 0 by the constructor check
        if not den_n > 0.0:
            return None
        c = mu / den_n                                          # dF^t/dTB
        k = omega1 * self._j12 / omega2
        a = self.r1 + k * self.r2
        d1w1_m10 = self.d1 * omega1 + self.M10
        if previous_torque is None:
            den = 1.0 - a * c
            if not den > 0.0:
                return None
            num = a * c * (d1w1_m10 + self.Mg) - d1w1_m10 + k * (self.d2 * omega2 + self.M20)
            teq = num / den
        else:
            teq = a * c * (d1w1_m10 + self.Mg + previous_torque) - d1w1_m10 + k * (self.d2 * omega2 + self.M20)
        th = a * force_error_bound + self._h_gain * omega2 * eta
        if not (math.isfinite(teq) and math.isfinite(th)):
            return None
        return teq, th

    def equivalent_torque(self, slip: float, omega1: float, omega2: float, vehicle_speed: float = 0.0,
                          previous_torque: float | None = None) -> float | None:
        """TB_eq of (19) [N.m] (unclamped), or None where undefined (see :meth:`torques`)."""
        result = self.torques(slip, omega1, omega2, vehicle_speed, 0.0, 0.0, previous_torque)
        return None if result is None else result[0]

    def friction_force(self, slip: float, omega1: float, brake_torque: float, vehicle_speed: float = 0.0
                       ) -> float:
        """F^t = mu^ F^n [N] of (4)-(5) at brake torque ``brake_torque``."""
        mu = self.mu(slip, vehicle_speed)
        return mu * (self.d1 * omega1 + self.M10 + brake_torque + self.Mg) / (
            self.L * (self.sin_phi - mu * self.cos_phi))


class SMC(Controller):
    """Sliding-mode slip controller: s = lambda - lambda_R (9), TB = TB_eq - TB_h s / (|s| + delta).

    Parameters
    ----------
    params : mapping, optional
        See :data:`controllers.parameters.SMC_PARAMETERS`: Ts, brake_torque_max, v_min, eta, delta,
        force_error_bound, the nominal model (defaults: the plant's) and equivalent_torque.
    """

    name = "smc"
    PARAMETERS = SMC_PARAMETERS

    def __init__(self, params: Mapping[str, Any] | None = None):
        super().__init__(params)
        p = self.params
        self.eta, self.delta, self.force_error_bound = p["eta"], p["delta"], p["force_error_bound"]
        self.model = NominalModel(p)
        self.explicit = p["equivalent_torque"] == "explicit"
        #: the brake torque output at the previous sample (the explicit form of (19)); 0 before the first
        self.previous_torque = 0.0

    def _sliding(self, slip: float, slip_ref: float) -> float:
        """The sliding variable (9); sets ``slip_predicted`` (here: the slip)."""
        self.slip_predicted = slip
        return slip - slip_ref

    def _law(self, slip, slip_ref, omega1, omega2, vehicle_speed, active):
        s = self._sliding(slip, slip_ref)
        self.sliding_variable = s
        if not active:
            return None
        torques = self.model.torques(slip, omega1, omega2, vehicle_speed, self.eta, self.force_error_bound,
                                     self.previous_torque if self.explicit else None)
        if torques is None:
            return None
        teq, th = torques
        delta = self.delta
        if delta > 0.0:
            switch = s / ((s if s >= 0.0 else -s) + delta)
        else:
            switch = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
        return teq - th * switch

    def _advance(self) -> None:
        # the state: the low-speed switch, and the last output for the explicit (19)
        self.previous_torque = self.brake_torque


class GraySMC(GrayPrediction, SMC):
    """GSMC: the SMC law on the gray sliding point s = e + e_p (40).

    Parameters
    ----------
    params : mapping, optional
        See :data:`controllers.parameters.GSMC_PARAMETERS`: the SMC's plus n, H, shift_floor,
        predict_reference.
    """

    name = "gsmc"
    PARAMETERS = GSMC_PARAMETERS

    def _sliding(self, slip: float, slip_ref: float) -> float:
        return (slip - slip_ref) + (self._predict(slip) - self._predict_reference(slip_ref))
