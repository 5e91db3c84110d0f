"""What the report runs and how it judges: the criteria, the noise readings, the roads, the grid.

Every controller, reference and system comes from :mod:`cosim.registry`; every model value the report
quotes comes from the parameter tables (:mod:`plant.parameters`, :mod:`controllers.parameters`) or
from :mod:`cosim.scenario`, so that the report says what was run.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from controllers.parameters import GRAY, REFERENCE_PARAMETERS
from plant.parameters import PARAMETERS_BY_NAME

from .. import metrics as _metrics
from .. import registry
from .. import scenario as _scenario
from ..figures import KMH_PER_MS

CONTROLLERS: tuple[str, ...] = tuple(registry.CONTROLLERS)
REFERENCES: tuple[str, ...] = registry.REFERENCES
LOCKED = "locked"
LABELS: dict[str, str] = {**{c.name: c.label for c in registry.CONTROLLERS.values()},
                          LOCKED: "locked wheel (no ABS)"}
#: The systems, reference-major: every controller with the constant reference, then with the velocity one.
SYSTEM_NAMES: tuple[str, ...] = tuple(name for ref in REFERENCES for name, (_, r) in registry.SYSTEMS.items()
                                      if r == ref)

#: Model values the report quotes (the defaults of the parameter tables and the scenario).
REF_SLIP: float = REFERENCE_PARAMETERS["constant_slip"].value      # the constant reference slip
V_EPS: float = PARAMETERS_BY_NAME["v_eps"].value                   # slip and friction fade out below it
STOP_SPEED: float = PARAMETERS_BY_NAME["stop_speed"].value         # plant.stopped below it
TORQUE_MAX: float = PARAMETERS_BY_NAME["brake_torque_max"].value
V0_KMH: float = _scenario.scenario(*registry.SYSTEMS[registry.DEFAULT_SYSTEM])["plant"]["v0"] * KMH_PER_MS
STEP: float = _scenario.STEP
SYSTEM_STOP_TIME: float = _scenario.STOP_TIME                      # the SSP systems' default stop time

#: Upper bound of every run [s]; runs end when the car is at rest (plant.stopped).
STOP_TIME = 30.0
#: The initial transient (:data:`cosim.metrics.TRANSIENT`) is excluded from the tracking criterion; its
#: band and that of the convergence ("reach") time is :data:`cosim.metrics.SETTLING_BAND`.
#: A controller tracks the reference if |slip - slip_ref| <= SETTLING_BAND for at least this fraction of the
#: ABS-active time after TRANSIENT.
TRACK_FRACTION = 0.9
#: "About the same" stopping distance: the controllers' mean distances within this relative spread.
DISTANCE_TOLERANCE = 0.05
#: A claim "holds" when its inequality holds in at least this fraction of the (paired) seeds.
CONSISTENT = 0.9
#: The locked-wheel baseline: the low-speed switch above any speed turns the ABS off from t = 0.
LOCKED_V_MIN = 100.0
#: Worker restarts allowed after a worker process died.
MAX_RESTARTS = 3
#: "Near the reference" for the noise question: |steady-state error| at most this for every system.
NEAR_REFERENCE = 0.05

#: The paper's "noise power 1e-5" (section V; its sample time not given).
PAPER_NOISE_POWER = 1e-5
_TN = _scenario.PAPER_NOISE["noise_sample_time"]


def sci(x: float) -> str:
    """``x`` in the shortest form, exponents without padding: 1e-05 -> "1e-5"."""
    text = f"{x:g}"
    mantissa, e, exponent = text.partition("e")
    return f"{mantissa}e{int(exponent)}" if e else text


def _ms(seconds: float) -> str:
    return f"{1e3 * seconds:g} ms"


#: Readings of the paper's "noise power 1e-5" (section V; sample time not given). name -> (plant
#: parameters, description). "variance" is the project's choice (cosim.scenario.PAPER_NOISE).
NOISE_READINGS: dict[str, tuple[dict[str, float], str]] = {
    "variance": ({"noise_power": _scenario.PAPER_NOISE["noise_power"], "noise_sample_time": _TN},
                 f"{sci(PAPER_NOISE_POWER)} is the variance of the {_ms(_TN)} samples (Simulink power "
                 f"{sci(_scenario.PAPER_NOISE['noise_power'])} at Tn = {_ms(_TN)})"),
    "simulink": ({"noise_power": PAPER_NOISE_POWER, "noise_sample_time": _TN},
                 f"Simulink band-limited white noise, power {sci(PAPER_NOISE_POWER)} at the {_ms(_TN)} step "
                 "(variance = power / Tn)"),
    "simulink-tn0.1": ({"noise_power": PAPER_NOISE_POWER, "noise_sample_time": 0.1},
                       f"Simulink power {sci(PAPER_NOISE_POWER)} at the block's default sample time Tn = {0.1:g} s"),
    "none": ({"noise_power": 0.0, "noise_sample_time": _TN}, "no noise"),
}
MAIN_READING = "variance"
#: The other master algorithm, run on a few seeds to check that no verdict hangs on the one-step
#: delay of Jacobi.
GAUSS_SEIDEL = "gauss-seidel"


def sigma(reading: str) -> float:
    """Standard deviation of the slip noise under ``reading``: sqrt(power / Tn)."""
    p = NOISE_READINGS[reading][0]
    return math.sqrt(p["noise_power"] / p["noise_sample_time"])


#: The gray predictor grid of the open question; the paper's cell is the gray defaults.
GRID_H = tuple(range(1, 21))
GRID_N = tuple(range(4, 11))
QUICK_GRID_H = (1, 5, 10, 20)
QUICK_GRID_N = (4, 5, 8)
DEFAULT_H = next(p.value for p in GRAY if p.name == "H")
DEFAULT_N = next(p.value for p in GRAY if p.name == "n")

#: Roads of the open question: name -> (label, base system, parameter overrides). On snow the plant,
#: the reference table and the controller's nominal friction model are the LuGre curves (8) of the
#: snow preset (there is no low-friction Inteco curve; dry LuGre makes the rig's lever
#: self-energising, see controllers.smc).
ROADS: dict[str, tuple[str, str, dict[str, dict[str, Any]]]] = {
    "dry": (f"dry rig (Inteco curve (7)), constant reference {REF_SLIP:g}", "gsmc-constant", {}),
    "snow": ("snow (LuGre (8), snow preset), velocity reference lambda*(V) of snow", "gsmc-velocity", {
        "plant": {"friction_model": "lugre", "road": "snow"},
        "reference": {"mode": "velocity", "road": "snow"},
        "controller": {"friction_model": "lugre", "road": "snow"},
    }),
}

#: Other low-friction presets, run once (GSMC, velocity reference of the same road) to show why the
#: open question uses snow.
PROBE_ROADS = ("wet", "ice")

#: The SMC control experiment: the plain SMC with this fraction of its boundary layer delta.
CONTROL_DELTA_FACTOR = 0.5
CONTROL_DELTA: float = CONTROL_DELTA_FACTOR * registry.controller("smc").parameters["delta"].value

def columns() -> dict[str, tuple[str, str, str]]:
    """Every metric of the report, name -> (label, unit, format): cosim.metrics.COLUMNS, then the report's
    own, cosim.metrics.TRACKING_COLUMNS."""
    return {**_metrics.COLUMNS, **_metrics.TRACKING_COLUMNS}


# -- how robust are the verdicts: the readings the paper leaves open ----------------------------
@dataclass(frozen=True)
class Reading:
    """One reading of what the paper leaves open, varied alone from the report's default (or, for
    :data:`FAITHFUL`, combined).

    ``params`` are the overrides per component, ``controllers`` the controllers whose runs it changes
    (the other systems' runs are the default ones, seed by seed: the parameter does not exist there);
    ``source`` says which runs measure it: "robust" (runs of its own, :data:`ROBUST_SEEDS` seeds),
    "algo" (the Gauss-Seidel runs) or "noise" (the noise readings' runs)."""

    label: str
    description: str
    params: dict[str, dict[str, Any]] = field(default_factory=dict)
    controllers: tuple[str, ...] = CONTROLLERS
    algorithm: str = "jacobi"
    source: str = "robust"


def _h(name: str) -> Any:
    return next(p.value for p in GRAY if p.name == name)


#: GPID's own horizon and window: the paper states H = 10 for the GSMC only.
GPID_H_ALT = 1
GPID_N_ALT = 10
#: The low-speed regularisation scale of the v_eps reading [m/s] (a tenth of the default).
V_EPS_ALT = 0.1
#: The brake actuator's lag time constant 1/c31 [s] (quoted in the reading's description).
LAG_TAU: float = 1.0 / PARAMETERS_BY_NAME["c31"].value
FAITHFUL = "faithful"

#: The readings of the robustness table, in its column order (the default first).
READINGS: dict[str, Reading] = {
    "default": Reading("default", "the report's choices (the tables above)", source="main"),
    "explicit-eq19": Reading("explicit (19)", "SMC/GSMC: `controller.equivalent_torque = explicit` — (19) as the "
                             "paper writes it, Ft estimated at the previous sample's torque",
                             {"controller": {"equivalent_torque": "explicit"}}, ("smc", "gsmc")),
    "brake-lag": Reading("brake lag", f"`plant.brake_lag = true`: Inteco's first-order actuator lag, τ = 1/c31 = "
                         f"{1e3 * LAG_TAU:.0f} ms", {"plant": {"brake_lag": True}}),
    "v_eps": Reading(f"v_ε = {V_EPS_ALT:g}", f"`plant.v_eps = {V_EPS_ALT:g}` m/s: the standstill regularisation a "
                     f"tenth of Inteco's {V_EPS:g} m/s", {"plant": {"v_eps": V_EPS_ALT}}),
    "gpid-H": Reading(f"GPID H = {GPID_H_ALT}", f"GPID `controller.H = {GPID_H_ALT}` (the paper states H = "
                      f"{_h('H')} for the GSMC only)", {"controller": {"H": GPID_H_ALT}}, ("gpid",)),
    "gpid-n": Reading(f"GPID n = {GPID_N_ALT}", f"GPID `controller.n = {GPID_N_ALT}` (window; the paper's {_h('n')})",
                      {"controller": {"n": GPID_N_ALT}}, ("gpid",)),
    "predict-reference": Reading("forecast λR", "GPID/GSMC: `controller.predict_reference = true` — the "
                                 "predictor forecasts the reference too", {"controller": {"predict_reference": True}},
                                 ("gpid", "gsmc")),
    "pid-literal": Reading("PID Tf = 0", "PID/GPID: `controller.Tf = 0` — the derivative as the paper writes it, "
                           "no filter", {"controller": {"Tf": 0.0}}, ("pid", "gpid")),
    GAUSS_SEIDEL: Reading("Gauss-Seidel", "the Gauss-Seidel master (no one-step delay of the torque)",
                          algorithm=GAUSS_SEIDEL, source="algo"),
    "encoder": Reading("encoder", "`plant.encoder = true`: the wheel speeds from quantised encoder angles "
                       "(2π/2048, 1 ms quotients)", {"plant": {"encoder": True}}),
    "simulink": Reading("noise: simulink", NOISE_READINGS["simulink"][1], source="noise"),
    "simulink-tn0.1": Reading("noise: Tn = 0.1 s", NOISE_READINGS["simulink-tn0.1"][1], source="noise"),
    "none": Reading("no noise", "no measurement noise (one run: the runs are deterministic)", source="noise"),
    FAITHFUL: Reading("faithful", "explicit (19) + forecast λR + Gauss-Seidel (the paper's own choices where it "
                      "states one; see the text)",
                      {"controller": {"equivalent_torque": "explicit", "predict_reference": True}},
                      algorithm=GAUSS_SEIDEL),
}
#: Paired noise seeds of each reading with runs of its own ("robust" and "algo").
ROBUST_SEEDS = 20
QUICK_ROBUST_SEEDS = 1


def reading_params(reading: str, controller: str) -> dict[str, dict[str, Any]]:
    """The overrides of ``reading`` that apply to ``controller`` (a controller parameter only where the
    controller has it)."""
    r = READINGS[reading]
    from controllers.parameters import CONTROLLER_PARAMETERS
    out: dict[str, dict[str, Any]] = {}
    for component, values in r.params.items():
        kept = {k: v for k, v in values.items()
                if component != "controller" or k in CONTROLLER_PARAMETERS[controller]}
        if kept:
            out[component] = kept
    return out
