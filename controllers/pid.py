"""PID and gray PID (GPID) wheel-slip controllers (paper, section V-A; docs/MODEL.md, "Controllers").

Discrete law, sample k, sample time Ts, on the error e_k = slip_ref_k - y_k (y = the measured slip
for PID, the gray prediction lambda^(k+H) of (39) for GPID; a GPID with ``predict_reference`` uses the
reference's own forecast lambda_R^(k+H) for slip_ref_k, see :class:`controllers.gray.GrayPrediction`):

    P_k = Kp e_k
    I_k = I_{k-1} + Ki Ts e_k                                  backward Euler, I_{-1} = 0
    D_k = (Tf D_{k-1} + Kd (e_k - e_{k-1})) / (Tf + Ts)        backward Euler of Tf D' + D = Kd e'
    v_k = P_k + I_k + D_k,     u_k = min(max(v_k, 0), brake_torque_max)

with e_{-1} = e_0 and D_{-1} = 0, so the first sample has no derivative kick (D_0 = 0). Tf = 0 gives
the plain backward difference D_k = Kd (e_k - e_{k-1}) / Ts: the paper's law read literally (it
gives no filter), one of the readings the report compares.

Why a derivative filter, default Tf = 0.01 s (the Simulink PID block's default filter coefficient
N = 100, Tf = 1/N; the paper gives none): near the operating point the sampled slip responds to the
torque as Delta lambda_{k+1} = Delta lambda_k - b Delta TB_k with b = Ts r1 (1 - A c) / (omega2 r2 J1)
= 5.6e-4 per N.m at 19 m/s. With the pure difference the derivative alone has loop gain
b Kd / Ts = 1.1 and the closed loop has a pole at z = -1.27 (Gauss-Seidel; Jacobi: |z| = 1.13): in
the simulated loop the torque then switches between 0 and about 8.4 N.m every sample (limit cycle,
slip +-0.002). With Tf = 0.01 s this linear model is stable down to 3.7 m/s (Gauss-Seidel) and
7.4 m/s (Jacobi); the simulated loop, where the friction slope also acts, holds the slip within
0.02 of the reference down to 4 m/s and within 0.03 down to 2.3 m/s in Jacobi (controllers.switch).

Anti-windup by conditional integration: if v_k (with the updated I_k) exceeds brake_torque_max while
e_k > 0, or is below 0 while e_k < 0, the integrator is held, I_k = I_{k-1}, and v_k is formed with
the held value. So the integrator never grows while the output is saturated in the direction of
the error, and it unwinds as soon as the error changes sign.

For a constant error e0 and no saturation the law gives u_k = Kp e0 + Ki Ts (k + 1) e0 (k >= 0).

While the ABS is off (below v_min, latched) the state is held and the output is brake_torque_max.
"""
from __future__ import annotations

from typing import Any, Mapping

from .base import Controller
from .gray import GrayPrediction
from .parameters import GPID_PARAMETERS, PID_PARAMETERS

__all__ = ["PID", "GrayPID"]


class PID(Controller):
    """PID on e = slip_ref - slip with conditional-integration anti-windup (module docstring).

    Parameters
    ----------
    params : mapping, optional
        See :data:`controllers.parameters.PID_PARAMETERS`: Ts, brake_torque_max, v_min, Kp, Ki, Kd, Tf.
    """

    name = "pid"
    PARAMETERS = PID_PARAMETERS

    def __init__(self, params: Mapping[str, Any] | None = None):
        super().__init__(params)
        p = self.params
        self.Kp, self.Ki, self.Kd, self.Tf = p["Kp"], p["Ki"], p["Kd"], p["Tf"]
        self._ki_ts = self.Ki * self.Ts
        self._d_gain = self.Kd / (self.Tf + self.Ts)
        self._d_memory = self.Tf / (self.Tf + self.Ts)
        # the state x_k: integrator, previous error (None before the first sample), filtered derivative
        self.integral = 0.0
        self._e_prev: float | None = None
        self._d_prev = 0.0
        self._next: tuple[float, float | None, float] = (0.0, None, 0.0)   # (integral, e, d) at commit

    def _controlled(self, slip: float) -> float:
        """The controlled variable y_k: the measured slip (the gray predictor's prediction for GPID)."""
        self.slip_predicted = slip
        return slip

    def _reference(self, slip_ref: float) -> float:
        """The reference the controlled variable is compared with (GPID: optionally its forecast)."""
        return slip_ref

    def _law(self, slip, slip_ref, omega1, omega2, vehicle_speed, active):
        e = self._reference(slip_ref) - self._controlled(slip)
        if not active:
            self._next = (self.integral, self._e_prev, self._d_prev)
            return None
        e_prev = e if self._e_prev is None else self._e_prev
        d = self._d_memory * self._d_prev + self._d_gain * (e - e_prev)
        pd = self.Kp * e + d
        integral = self.integral + self._ki_ts * e
        v = pd + integral
        if (v > self.brake_torque_max and e > 0.0) or (v < 0.0 and e < 0.0):
            integral = self.integral          # conditional integration: hold while saturated
            v = pd + integral
        self._next = (integral, e, d)
        return v

    def _advance(self) -> None:
        self.integral, self._e_prev, self._d_prev = self._next


class GrayPID(GrayPrediction, PID):
    """GPID: the PID fed the gray-predicted slip lambda^(k+H) (39) instead of the slip.

    Parameters
    ----------
    params : mapping, optional
        See :data:`controllers.parameters.GPID_PARAMETERS`: the PID's plus n, H, shift_floor,
        predict_reference (e = lambda_R^(k+H) - lambda^(k+H) when on).
    """

    name = "gpid"
    PARAMETERS = GPID_PARAMETERS

    def _controlled(self, slip: float) -> float:
        return self._predict(slip)

    def _reference(self, slip_ref: float) -> float:
        return self._predict_reference(slip_ref)
