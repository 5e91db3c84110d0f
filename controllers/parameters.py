"""One description of every controller and reference parameter: name, default, unit, source, range.

The tables reuse :class:`plant.parameters.Parameter` and :func:`plant.parameters.resolve`, so the
controllers validate their parameters exactly like the plant does and the FMU declarations can be
generated from these tables the same way. One table per controller: :data:`PID_PARAMETERS`,
:data:`GPID_PARAMETERS`, :data:`SMC_PARAMETERS`, :data:`GSMC_PARAMETERS` (see
:data:`CONTROLLER_PARAMETERS`), and :data:`REFERENCE_PARAMETERS` for the reference slip.

Every controller table starts with the parameters all four share (:data:`COMMON`): the sample time,
the torque limit and the low-speed switch. The SMC tables carry the controller's own nominal model of
the rig (:data:`NOMINAL`); its defaults are the plant's defaults, taken from
:data:`plant.parameters.PARAMETERS_BY_NAME` (not copied), so that the nominal model is exact unless a
mismatch is asked for.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Mapping

from plant.friction import ROAD_CONDITIONS
from plant.parameters import CHOSEN, PAPER, PARAMETERS_BY_NAME, Parameter, resolve

__all__ = ["COMMON", "GRAY", "PID", "SMC", "NOMINAL", "SMC_READINGS", "GRAY_READINGS", "PID_PARAMETERS",
           "GPID_PARAMETERS",
           "SMC_PARAMETERS", "GSMC_PARAMETERS", "CONTROLLER_PARAMETERS", "REFERENCE_PARAMETERS",
           "table", "defaults", "resolve", "V_MIN", "FORCE_ERROR_BOUND"]

#: Default of the low-speed switch [m/s]: the ABS is switched off below it. Chosen from closed-loop
#: measurements (``cosim.engines.core_loop``, all four controllers, Jacobi and Gauss-Seidel, constant and
#: velocity-dependent reference): see the module docstring of :mod:`controllers.switch`.
V_MIN = 3.0

#: Default |Ft - F^t|max [N] of (26): the largest difference of the friction force (4)-(5) between
#: the rig's two documented parameter sets (manual column and Inteco model file, docs/MODEL.md "Parameters")
#: over slip [0, 1], brake torque [0, 9.03] N.m and speeds 1-19.4 m/s is 0.0030 N (measured by
#: ``tests/unit/test_smc.py::test_force_error_bound_default_covers_parameter_sets``); rounded up to 0.01 N.
FORCE_ERROR_BOUND = 0.01


def _p(*args, **kwargs) -> Parameter:
    return Parameter(*args, **kwargs)


#: Parameters every controller has.
COMMON: tuple[Parameter, ...] = (
    _p("Ts", 1e-3, "s", PAPER + ", section V: 1 ms sampling period", "controller sample time", low=0.0, high=1.0),
    _p("brake_torque_max", 9.03, "N.m", "Inteco ABS user's manual, section 5: b(1) = 15.24 - 6.21",
       "upper limit of the brake torque command; the output is clamped to [0, brake_torque_max]", low=0.0),
    _p("v_min", V_MIN, "m/s", CHOSEN + "; paper section V gives no value (closed-loop measurement, "
       "see controllers.switch)",
       "below this car speed the ABS is switched off (latched) and the full brake torque is applied; "
       "0 never switches off", low=0.0, low_inclusive=True, high=100.0),
)

#: The gray predictor GM(1,1) of the gray controllers, (27)-(39).
GRAY: tuple[Parameter, ...] = (
    _p("n", 5, "", PAPER + ", section IV: five data points (n >= 4 required)",
       "window: number of past samples of the GM(1,1) model", low=4, low_inclusive=True, high=1000),
    _p("H", 10, "", PAPER + ", section V: step size ten", "prediction horizon in samples (39)",
       low=1, low_inclusive=True, high=100000),
    _p("shift_floor", 1.0, "1", CHOSEN + " (the paper assumes a nonnegative sequence (27))",
       "a window whose minimum is below this value is shifted up to it before the GM(1,1) fit "
       "and the prediction shifted back", low=0.0),
)

#: PID gains on e = slip_ref - slip.
PID: tuple[Parameter, ...] = (
    _p("Kp", 500.0, "N.m", PAPER + ", section V-A", "proportional gain", low=0.0, low_inclusive=True),
    _p("Ki", 15.0, "N.m/s", PAPER + ", section V-A", "integral gain", low=0.0, low_inclusive=True),
    _p("Kd", 2.0, "N.m.s", PAPER + ", section V-A", "derivative gain", low=0.0, low_inclusive=True),
    _p("Tf", 0.01, "s", CHOSEN + " (paper gives none): Simulink PID block default N = 100, Tf = 1/N; "
       "0 = pure backward difference, unstable with Kd = 2 at Ts = 1 ms (controllers.pid)",
       "time constant of the first-order filter on the derivative term", low=0.0, low_inclusive=True,
       high=10.0),
)

#: Sliding-mode design parameters (20)-(26).
SMC: tuple[Parameter, ...] = (
    _p("eta", 1.2, "1/s", PAPER + ", section V-A", "reaching-condition margin eta of (20), strictly positive",
       low=0.0),
    _p("delta", 0.2, "1", PAPER + ", section V-A",
       "boundary-layer width of s/(|s| + delta); 0 gives sgn(s)", low=0.0, low_inclusive=True, high=100.0),
    _p("force_error_bound", FORCE_ERROR_BOUND, "N",
       CHOSEN + ": rig manual vs model-file parameter sets differ by <= 0.0030 N in Ft",
       "|Ft - F^t|max of (26), the bound of the friction-force estimation error (F taken with equality)",
       low=0.0, low_inclusive=True),
)

#: Readings of the sliding-mode law that the paper leaves open (a block of its own: the design values
#: above are the paper's).
SMC_READINGS: tuple[Parameter, ...] = (
    _p("equivalent_torque", "exact", "", CHOSEN + ": the paper writes (19) explicitly in an estimate of Ft, "
       "which (5) makes depend on the brake torque itself",
       "exact: (19) solved with Fn at the equivalent torque itself; explicit: (19) evaluated with the "
       "estimate of Ft at the previous sample's brake torque (controllers.smc)",
       choices=("exact", "explicit")),
)

#: Readings of the gray predictor that the paper leaves open.
GRAY_READINGS: tuple[Parameter, ...] = (
    _p("predict_reference", False, "", CHOSEN + ": the paper's introduction says the predictor estimates the "
       "slip and the reference; its equations (39)-(40) forecast only the slip",
       "forecast the reference slip H samples ahead with its own GM(1,1) predictor (same n, H, shift_floor) "
       "and use it in place of the reference in the forecast error"),
)


def _nominal(name: str) -> Parameter:
    """The plant's parameter ``name``, re-described as a parameter of the controller's nominal model."""
    p = PARAMETERS_BY_NAME[name]
    return dataclasses.replace(p, source=f"plant default ({p.source})",
                               description="nominal model: " + p.description)


#: The controller's own nominal model of the rig, for the equivalent torque (19) and (5). The
#: friction entries select mu^(lambda, V): the Inteco polynomial (7) by default, or LuGre (8).
NOMINAL: tuple[Parameter, ...] = tuple(_nominal(name) for name in (
    "r1", "r2", "J1", "J2", "d1", "d2", "M10", "M20", "Mg", "L", "phi",
    "friction_model", "road", "sigma0", "sigma1", "sigma2", "mu_c", "mu_s", "v_s", "patch_length"))


def _table(*groups: tuple[Parameter, ...]) -> dict[str, Parameter]:
    result: dict[str, Parameter] = {}
    for group in groups:
        for p in group:
            if p.name in result:
                raise RuntimeError(f"parameter {p.name!r} declared twice")
            result[p.name] = p
    return result


PID_PARAMETERS: dict[str, Parameter] = _table(COMMON, PID)
# the readings last: the variables declared before them keep their value references
GPID_PARAMETERS: dict[str, Parameter] = _table(COMMON, PID, GRAY, GRAY_READINGS)
SMC_PARAMETERS: dict[str, Parameter] = _table(COMMON, SMC, NOMINAL, SMC_READINGS)
GSMC_PARAMETERS: dict[str, Parameter] = _table(COMMON, SMC, GRAY, NOMINAL, SMC_READINGS, GRAY_READINGS)

#: Controller name -> its parameter table.
CONTROLLER_PARAMETERS: dict[str, dict[str, Parameter]] = {
    "pid": PID_PARAMETERS, "gpid": GPID_PARAMETERS, "smc": SMC_PARAMETERS, "gsmc": GSMC_PARAMETERS,
}

#: The reference slip generator (docs/MODEL.md, "Reference slip"; paper section V).
REFERENCE_PARAMETERS: dict[str, Parameter] = _table((
    _p("mode", "constant", "", PAPER + ", section V: two cases",
       "constant reference slip, or the peak slip lambda*(V) of the LuGre curves at the Fig. 3 speeds",
       choices=("constant", "velocity")),
    _p("constant_slip", 0.2, "1", PAPER + ", section V: lambda = 0.2", "reference slip of the constant mode",
       low=0.0, high=1.0),
    _p("road", "dry", "", CHOSEN, "road condition of the LuGre curves of the velocity mode; the input "
       "road_factor multiplies its factor", choices=tuple(ROAD_CONDITIONS)),
    _p("follow_road", True, "", CHOSEN + " (docs/MODEL.md, \"Roads that change\")",
       "velocity mode: true, the curves of the road under the wheel at every sample (input road_factor); "
       "false, those of the road under the wheel at the first sample, kept (a reference that cannot see "
       "the road change, as a real ABS that must estimate it)"),
),)


def table(controller: str) -> dict[str, Parameter]:
    """The parameter table of ``controller`` ("pid", "gpid", "smc" or "gsmc")."""
    try:
        return CONTROLLER_PARAMETERS[controller]
    except KeyError:
        raise ValueError(f"controller = {controller!r} is not allowed: must be one of "
                         + ", ".join(repr(c) for c in CONTROLLER_PARAMETERS)) from None


def defaults(parameters: Mapping[str, Parameter]) -> dict[str, Any]:
    """The default value of every parameter of a table."""
    return {name: p.value for name, p in parameters.items()}
