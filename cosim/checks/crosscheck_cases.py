"""The cases of the cross-check (:mod:`cosim.checks.crosscheck`): what each reference holds and its
tolerance, derived from :mod:`cosim.registry` (every SSP system, every FMU).

**FMU cases** (each FMU on its own): run with ``fmpy.simulate_fmu`` (``output_interval`` = StepSize;
fmpy ignores ``step_size`` for co-simulation), inputs from ``_in.csv`` set at every communication
point t_k before the step from t_k (the inputs are sampled at the grid; the FMUs hold them over the
step), outputs recorded after each step, at t_k+1, before the next inputs are set. For the
feedthrough FMUs (controllers, reference) the row at t_k+1 therefore holds the output computed from
the inputs of t_k: the value the FMU holds until its inputs change.

* ``AbsRig``: the plant at its defaults with a brake-torque profile that rolls, locks, releases (a
  negative command, clamped to 0) and locks again (a command above the limit, clamped to 9.03 N.m)
  until standstill; ``AbsRig-options``: the same profile with every optional model on (LuGre
  friction on a wet road, brake lag, encoders, seeded noise).
* ``SlipReference``: velocity mode on a speed ramp 32 -> 0 m/s (covers both clamps of the table).
* the four controllers: the inputs the controller received in the closed loop of its
  ``<controller>-velocity`` system (Jacobi, the paper's scenario with its seeded noise), at their
  defaults (the scenario's values). Its outputs then equal that run's controller columns exactly.

**System cases**: the eight SSP systems through :mod:`cosim.master`, Jacobi, the scenario parameters
of their SSVs (70 km/h, noise power 1e-8 with seed 0), 1 ms, until the plant reports ``stopped``.

**Tolerances**: the RelTol of each case is :data:`REL_TOL`, the smallest power of ten at least 20
times the largest deviation that round-off can cause in that case (at least 1e-9), measured by
running the Python cores the FMUs wrap with every result of math.tanh, exp, expm1 and sqrt moved by
one ulp at random (a stand-in for another platform's libm). ``tests/system/test_crosscheck.py`` repeats that measurement
(each case must stay within a tenth of its RelTol) and shows that a relative change of 1e-4 in the
rig inertia J1, or another noise seed, exceeds the RelTol of every system.

A case the tables do not name (a new controller, reference mode or FMU) gets the stated default of
its kind (:func:`rel_tol`) until it is measured; ``test_tolerances_cover_round_off`` says when a
default is too tight.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from controllers.parameters import REFERENCE_PARAMETERS

from .. import registry
from .. import scenario as _scenario

STEP = 1e-3

#: Real signals of the systems' references (component.variable, as the master names its columns).
SYSTEM_SIGNALS = ("plant.omega1", "plant.omega2", "plant.slip", "plant.slip_measured", "plant.distance",
                  "plant.stopped", "reference.slip_ref", "controller.brake_torque", "controller.abs_active")
#: The controller's own diagnostic, stored as the tenth signal (a controller not named: none).
SYSTEM_EXTRA = {"pid": (), "gpid": ("controller.slip_predicted",), "smc": ("controller.sliding_variable",),
                "gsmc": ("controller.sliding_variable",)}
#: Controller inputs -> the closed-loop column that drives them (cosim.scenario.CONNECTIONS).
CONTROLLER_INPUTS = {c.input: f"{c.source}.{c.output}" for c in _scenario.CONNECTIONS if c.target == "controller"}
CONTROLLER_OUTPUTS = ("brake_torque", "abs_active", "slip_predicted", "sliding_variable")
#: The road's signal, stored as the tenth of a mu-jump system's (in place of the controller's own).
ROAD_SIGNALS = ("road.road_factor",)
PLANT_OUTPUTS = ("omega1", "omega2", "slip", "slip_measured", "friction_coefficient", "normal_force",
                 "friction_force", "brake_torque_applied", "distance", "stopped")

# Comparison tolerance per case, relative to each signal's range: max(1e-9, the smallest power of ten
# at least 20 x the largest round-off deviation measured; module docstring). Below 1e-9 the one-ulp
# model (4 functions; not pow, not another evaluation order) is not worth trusting, and 1e-9 of a
# range is still far below any physical effect. Measured worst cases (largest over the stored
# signals, 6 runs with random 1-ulp errors in tanh/exp/expm1/sqrt): AbsRig 1.9e-13 (both cases), the
# controllers driven alone <= 5.3e-14, RoadProfile 0 (no libm call), SlipReference 7.5e-8 (the golden-section search of the
# lambda*(V) table ends within ~1e-8, so its last digits follow the round-off), constant-reference
# systems <= 6.0e-10, velocity-reference systems: SMC and GSMC 1.5e-7, PID 1.1e-6, GPID 4.4e-5 (the
# table's last digits amplified by the loop gain: Kp = 500, and the gray extrapolation 10 steps ahead).

#: RelTol of an FMU driven alone, by model identifier (the plant and the controllers: the default).
FMU_REL_TOL: dict[str, float] = {registry.REFERENCE_FMU: 1e-5}
#: RelTol of an FMU not in :data:`FMU_REL_TOL`.
DEFAULT_FMU_REL_TOL = 1e-9
#: RelTol of a closed loop by reference mode: with the constant reference, every controller.
SYSTEM_REL_TOL: dict[str, float] = {"constant": 1e-7}
#: RelTol of a closed loop whose reference follows the speed (the SlipReference table), by controller.
VELOCITY_REL_TOL: dict[str, float] = {"pid": 1e-4, "gpid": 1e-3, "smc": 1e-5, "gsmc": 1e-5}
#: RelTol of the mu-jump systems with a reference (:data:`ROAD_SYSTEM_CASES`), measured like the others
#: (the reference's peak tables computed afresh under the round-off): GSMC dry -> snow 4.3e-8, PID
#: snow -> dry (the reference keeping the snow table) 1.9e-7.
ROAD_SYSTEM_REL_TOL: dict[str, float] = {"gsmc-dry-snow-70kmh-known": 1e-6, "pid-snow-dry-70kmh-initial": 1e-5}
#: RelTol of a system not covered above: the loosest measured (GPID with the velocity reference).
DEFAULT_SYSTEM_REL_TOL = 1e-3


def rel_tol(case: "Case") -> float:
    """The RelTol of ``case`` from the tables above, or the stated default of its kind."""
    if case.kind == "fmu":
        return FMU_REL_TOL.get(case.model, DEFAULT_FMU_REL_TOL)
    if case.model in ROAD_SYSTEM_REL_TOL:
        return ROAD_SYSTEM_REL_TOL[case.model]
    controller, reference = registry.SYSTEMS.get(case.model, (None, None))
    if reference in SYSTEM_REL_TOL:
        return SYSTEM_REL_TOL[reference]
    if reference == "velocity":
        return VELOCITY_REL_TOL.get(str(controller), DEFAULT_SYSTEM_REL_TOL)
    return DEFAULT_SYSTEM_REL_TOL


class CrossCheckError(Exception):
    """A usage problem: a missing reference, FMU or system (exit code 2)."""


# -- the cases --------------------------------------------------------------------------------------
def brake_profile(t: float) -> float:
    """AbsRig input [N.m]: ramp 0 -> 2.5 over 1 s (rolling), 9.03 (locks), -1 from 1.4 s (clamped to
    0: the wheel spins up again), 12 from 1.7 s (clamped to 9.03) until standstill."""
    if t < 1.0:
        return 2.5 * t
    if t < 1.4:
        return 9.03
    if t < 1.7:
        return -1.0
    return 12.0


def speed_ramp(t: float) -> float:
    """SlipReference input [m/s]: 32 -> 0 over 3.2 s (above and below the 6-30 m/s table)."""
    return max(32.0 - 10.0 * t, 0.0)


def distance_ramp(t: float) -> float:
    """RoadProfile input [m]: 0 -> 32 m over 3.2 s (every segment of :data:`ROAD_CASE_PROFILE`)."""
    return 10.0 * t


#: The RoadProfile case's road: dry, a step to snow at 10 m, a ramp to half-scale wet from 20 to 25 m.
ROAD_CASE_PROFILE = "dry:0,snow:10,wet*0.5:20+5"
#: The mu-jump systems with references: high -> low (GSMC, the reference reads the road) and low -> high
#: (PID, the reference keeps the initial road), from 70 km/h.
ROAD_SYSTEM_CASES = ("gsmc-dry-snow-70kmh-known", "pid-snow-dry-70kmh-initial")


@dataclass(frozen=True)
class Case:
    """One reference: an FMU driven alone (kind "fmu") or an SSP system (kind "system")."""

    name: str                     # folder name
    kind: str                     # "fmu" | "system"
    model: str                    # FMU model identifier, or the system name (the file prefix)
    outputs: tuple[str, ...]      # stored signals (without time)
    description: str
    start_values: dict[str, Any] = field(default_factory=dict)
    stop_time: float | None = None          # fixed stop time (FMU cases with a defined input)
    input_function: Callable[[float], float] | None = None
    input_name: str | None = None
    source_system: str | None = None        # controllers: the system whose run gives the inputs

    @property
    def folder(self) -> str:
        return f"{'fmus' if self.kind == 'fmu' else 'systems'}/{self.name}"

    @property
    def rel_tol(self) -> float:
        return rel_tol(self)


def _road_start_values(text: str) -> dict[str, Any]:
    """The RoadProfile parameters of a readable profile, choices as their codes, every segment in use."""
    from plant.road import PARAMETERS_BY_NAME, parse

    values = parse(text).parameters()
    return {k: PARAMETERS_BY_NAME[k].code(v) if PARAMETERS_BY_NAME[k].kind == "choice" else v
            for k, v in values.items()}


def _code(name: str, choice: str, table=None) -> int:
    """The FMI Integer of a choice parameter (the start values are given as the FMU takes them)."""
    from plant.parameters import PARAMETERS_BY_NAME

    return (table or PARAMETERS_BY_NAME)[name].code(choice)


def cases() -> list[Case]:
    """Every case, in the order they are written (systems first: they record the controllers' inputs)."""
    out = []
    for name, (controller, reference) in registry.SYSTEMS.items():
        label = registry.CONTROLLERS[controller].label
        out.append(Case(name, "system", name, SYSTEM_SIGNALS + SYSTEM_EXTRA.get(controller, ()),
                        f"{label} controller, {reference} reference slip: the closed loop of "
                        f"the SSP system {name} (the paper's scenario), Jacobi, 1 ms, to standstill"))
    for name in ROAD_SYSTEM_CASES:
        road = registry.ROAD_SYSTEMS[name]
        label = registry.CONTROLLERS[road.controller].label
        out.append(Case(name, "system", name, SYSTEM_SIGNALS + ROAD_SIGNALS,
                        f"{label} controller braking from {road.speed} km/h across a change from {road.before} to "
                        f"{road.after} at {road.jump:g} m, the velocity reference "
                        f"{'reading the road' if road.follow_road else 'keeping the initial road'}: the closed "
                        f"loop of the SSP system {name}, Jacobi, 1 ms, to standstill"))
    out.append(Case(registry.PLANT_FMU, "fmu", registry.PLANT_FMU, PLANT_OUTPUTS,
                    "the plant at its defaults, driven by a brake-torque profile (roll, lock, release, lock "
                    "to standstill)", stop_time=3.2, input_function=brake_profile, input_name="brake_torque"))
    out.append(Case(f"{registry.PLANT_FMU}-options", "fmu", registry.PLANT_FMU, PLANT_OUTPUTS,
                    "the plant with every optional model on (LuGre friction on a wet road, brake lag, "
                    "encoders, seeded noise), the same brake-torque profile",
                    start_values={"friction_model": _code("friction_model", "lugre"), "road": _code("road", "wet"),
                                  "brake_lag": True, "encoder": True, "noise_power": 1e-8, "seed": 7},
                    stop_time=3.2, input_function=brake_profile, input_name="brake_torque"))
    out.append(Case(registry.REFERENCE_FMU, "fmu", registry.REFERENCE_FMU, ("slip_ref", "mu_peak"),
                    "the velocity-dependent reference slip on a speed ramp 32 -> 0 m/s",
                    start_values={"mode": _code("mode", "velocity", REFERENCE_PARAMETERS)}, stop_time=3.2,
                    input_function=speed_ramp,
                    input_name="vehicle_speed"))
    out.append(Case(registry.ROAD_FMU, "fmu", registry.ROAD_FMU, ("road_factor", "segment"),
                    f"the road profile {ROAD_CASE_PROFILE} (a step and a ramp) on a distance ramp 0 -> 32 m",
                    start_values=_road_start_values(ROAD_CASE_PROFILE), stop_time=3.2,
                    input_function=distance_ramp, input_name="distance"))
    for c in registry.CONTROLLERS.values():
        out.append(Case(c.fmu, "fmu", c.fmu, CONTROLLER_OUTPUTS,
                        f"the {c.label} controller at its defaults, driven with the inputs it "
                        f"received in the closed loop of {c.name}-velocity (Jacobi, seeded noise)",
                        source_system=f"{c.name}-velocity"))
    return out
