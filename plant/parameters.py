"""One description of every rig parameter: name, default value, unit, source and allowed range.

The values come from the rig maker's documentation (Inteco, "ABS - The Laboratory Anti-lock Braking
System, User's Manual", section 5, manual column, for the quantities of the paper's Table I), the LuGre
passenger-tyre set of Canudas de Wit et al. 2003 and the sensor description of the paper (Oniz,
Kayacan, Kaynak 2009); docs/MODEL.md, "Parameters", lists them all. The FMU declaration, the SSP
connectors and the core's validation are all generated from :data:`RIG_PARAMETERS`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

MANUAL = "Inteco ABS user's manual, section 5 (manual column)"
MODEL_FILE = "Inteco abs_sim.mdl / sabs.m"
LUGRE = "Canudas de Wit et al. 2003, passenger tyre"
PAPER = "Oniz, Kayacan, Kaynak 2009"
CHOSEN = "abs-cosim choice (the paper leaves it open)"


@dataclass(frozen=True)
class Parameter:
    """A named, documented model parameter with its allowed range.

    ``low``/``high`` bound the value; ``low_inclusive``/``high_inclusive`` say whether the bound
    itself is allowed. ``choices`` lists the allowed names of a choice (kind "choice"): the cores and
    the user see the name, an FMU holds its code, the position in ``choices`` (an FMI Integer: every
    engine we support sets Integer values from an SSV, none an Enumeration and OMSimulator no String;
    docs/HOSTS.md). :meth:`check` takes either and returns the name; :meth:`code` gives the number.
    """

    name: str
    value: Any
    unit: str
    source: str
    description: str
    low: float | None = None
    high: float | None = None
    low_inclusive: bool = False
    high_inclusive: bool = True
    choices: tuple[str, ...] = ()
    kind: str = field(default="")

    def __post_init__(self):
        if not self.kind:
            if isinstance(self.value, str) and not self.choices:   # every text value is a choice (an FMI Integer)
                raise TypeError(f"parameter {self.name}: a text value needs its choices")
            kind = "choice" if self.choices else {bool: "bool", int: "int"}.get(type(self.value), "real")
            object.__setattr__(self, "kind", kind)

    def allowed(self) -> str:
        """The allowed range in words, for error messages."""
        if self.kind == "choice":
            return "one of " + ", ".join(f"{c!r} ({i})" for i, c in enumerate(self.choices))
        if self.kind == "bool":
            return "true or false"
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        left = "[" if self.low is not None and self.low_inclusive else "("
        right = "]" if self.high is not None and self.high_inclusive else ")"
        unit = f" {self.unit}" if self.unit and self.unit != "1" else ""
        what = "an integer" if self.kind == "int" else "a finite number"
        return f"{what} in {left}{lo}, {hi}{right}{unit}"

    def code(self, value: Any) -> int:
        """The FMI Integer of a choice: the position of its name (a name or a code; ValueError if neither)."""
        return self.choices.index(self.check(value))

    def check(self, value: Any) -> Any:
        """Return ``value`` converted to this parameter's kind, or raise ``ValueError``."""
        if self.kind == "choice":
            return self._choice(value)
        if self.kind == "bool":
            if isinstance(value, str):
                if value.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(f"{self.name} = {value!r} is not allowed: must be true or false")
                return value.lower() in ("true", "1")
            return bool(value)
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{self.name} = {value!r} is not a number: must be {self.allowed()}") from None
        bad = not math.isfinite(number)
        if self.low is not None:
            bad = bad or number < self.low or (number == self.low and not self.low_inclusive)
        if self.high is not None:
            bad = bad or number > self.high or (number == self.high and not self.high_inclusive)
        if self.kind == "int":
            bad = bad or number != int(number)
        if bad:
            raise ValueError(f"{self.name} = {value!r} is out of range: must be {self.allowed()}")
        return int(number) if self.kind == "int" else number

    def _choice(self, value: Any) -> str:
        """A choice's name from its name or its code (an int, or a float or string of one)."""
        if isinstance(value, str) and value in self.choices:
            return value
        try:
            number = float(value)
            index = int(number) if number == int(number) and not isinstance(value, bool) else -1
        except (TypeError, ValueError, OverflowError):
            index = -1
        if 0 <= index < len(self.choices):
            return self.choices[index]
        raise ValueError(f"{self.name} = {value!r} is not allowed: must be {self.allowed()}")


def _p(*args, **kwargs) -> Parameter:
    return Parameter(*args, **kwargs)


KMH = 1.0 / 3.6

#: Every parameter of the rig, its friction models and its sensors. Upper bounds (and the lower bounds
#: above 0) are physical: a wheel of 1 cm to 1 m, an inertia of 1e-5 to 100 kg.m2, a lever moment up
#: to 1000 N.m (50 times the rig's), friction coefficients of real tyres (mu <= 3): the model describes
#: a wheel-on-drum rig and a road tyre, and values far beyond make the state overflow (Mg = 1e300 gave
#: w ~ 2e295 rad/s) or divide by ~0 (r1 = 5e-324 gave NaN) after an accepted initialization.
RIG_PARAMETERS: tuple[Parameter, ...] = (
    # -- geometry and inertia (Table I of the paper, lost in extraction; values from the manual)
    _p("r1", 0.0995, "m", MANUAL, "upper (car) wheel radius",
       low=0.01, low_inclusive=True, high=1.0),
    _p("r2", 0.099, "m", MANUAL, "lower (road) wheel radius",
       low=0.01, low_inclusive=True, high=1.0),
    _p("J1", 7.53e-3, "kg.m2", MANUAL + "; model file 7.5281e-3", "upper wheel inertia",
       low=1e-5, low_inclusive=True, high=100.0),
    _p("J2", 25.60e-3, "kg.m2", MANUAL + "; model file 25.603e-3", "lower wheel inertia",
       low=1e-5, low_inclusive=True, high=100.0),
    _p("d1", 1.1874e-4, "kg.m2/s", MANUAL + " mean; model file 1.2e-4", "upper bearing viscous friction",
       low=0.0, low_inclusive=True, high=1.0),
    _p("d2", 2.1468e-4, "kg.m2/s", MANUAL + " mean; model file 2.25e-4", "lower bearing viscous friction",
       low=0.0, low_inclusive=True, high=1.0),
    _p("M10", 0.0032, "N.m", MANUAL + "; model file 0.003", "upper bearing static friction torque",
       low=0.0, low_inclusive=True, high=10.0),
    _p("M20", 0.0925, "N.m", MANUAL + "; model file 0.093", "lower bearing static friction torque",
       low=0.0, low_inclusive=True, high=10.0),
    _p("Mg", 19.62, "N.m", MANUAL + "; model file 19.6181", "gravity moment of the balance lever",
       low=0.0, high=1000.0),
    _p("L", 0.370, "m", MANUAL, "distance from the contact point to the lever axis",
       low=0.01, low_inclusive=True, high=10.0),
    _p("phi", 65.61, "deg", MANUAL, "angle between the contact normal and the lever line",
       low=0.0, high=90.0, high_inclusive=False),
    # -- brake actuator
    _p("brake_torque_max", 9.03, "N.m", MANUAL + ": b(1) = 15.24 - 6.21",
       "brake torque limit; the input is clamped to [0, brake_torque_max]", low=0.0, high=1e4),
    _p("brake_lag", False, "", MANUAL, "first-order brake actuator lag (off in the paper's simulations)"),
    _p("c31", 20.37, "1/s", MANUAL, "brake actuator bandwidth, lag time constant 1/c31",
       low=0.0, high=1e4),
    # -- regularisation at standstill and lock (Inteco's own simulation model)
    _p("omega_eps", 1.0, "rad/s", MODEL_FILE, "speed scale of sgn(w) = tanh(w / omega_eps)",
       low=1e-6, low_inclusive=True, high=100.0),
    _p("v_eps", 1.0, "m/s", MODEL_FILE, "below this combined speed slip and friction fade out",
       low=1e-6, low_inclusive=True, high=100.0),
    # -- initial condition and stop
    _p("v0", 70.0 * KMH, "m/s", PAPER + ", section V: 70 km/h", "initial car speed (both wheels rolling)",
       low=0.0, low_inclusive=True, high=100.0),
    _p("stop_speed", 0.01, "m/s", CHOSEN, "the car counts as stopped below this speed",
       low=0.0, high=10.0),
    # -- friction model
    _p("friction_model", "inteco", "", CHOSEN, "mu(lambda, V): Inteco polynomial (7) or LuGre (8)",
       choices=("inteco", "lugre")),
    _p("road", "dry", "", CHOSEN, "road condition: its factor scales h(vr) of the LuGre model, or the whole "
       "Inteco curve; the input road_factor multiplies it", choices=("dry", "wet", "snow", "ice")),
    _p("sigma0", 181.54, "1/m", LUGRE, "LuGre bristle stiffness", low=0.0, high=1e5),
    _p("sigma1", 0.7, "s/m", LUGRE, "LuGre bristle damping", low=0.0, low_inclusive=True, high=100.0),
    _p("sigma2", 0.0018, "s/m", LUGRE, "LuGre viscous friction", low=0.0, low_inclusive=True, high=10.0),
    _p("mu_c", 0.8, "1", LUGRE, "LuGre Coulomb friction level", low=0.0, high=2.0),
    _p("mu_s", 1.55, "1", LUGRE, "LuGre static friction level", low=0.0, high=3.0),
    _p("v_s", 6.57, "m/s", LUGRE, "LuGre Stribeck speed", low=0.0, high=100.0),
    _p("patch_length", 0.25, "m", LUGRE, "LuGre contact patch length",
       low=1e-3, low_inclusive=True, high=2.0),
    # -- sensors
    _p("noise_power", 0.0, "1", PAPER + " uses 1e-5 (section V)",
       "band-limited white noise power on the measured slip (Simulink semantics: variance = power / Tn)",
       low=0.0, low_inclusive=True, high=1.0),
    _p("noise_sample_time", 1e-3, "s", CHOSEN + ": the 1 ms sample time of the paper",
       "noise sample time Tn (each noise value is held for Tn)", low=0.0, high=10.0),
    _p("seed", 0, "", CHOSEN, "seed of the measurement noise", low=0, low_inclusive=True, high=2**31 - 1),
    _p("encoder", False, "", PAPER + ", section II", "quantise the wheel angles like the rig's encoders"),
    _p("encoder_resolution", 2 * math.pi / 2048, "rad", PAPER + ", section II: 2 pi / 2048",
       "encoder angle resolution", low=0.0, high=1.0),
    _p("encoder_sample_time", 1e-3, "s", PAPER + ", section V: 1 ms",
       "sample time of the differential quotients that form the measured speeds", low=0.0, high=1.0),
)

PARAMETERS_BY_NAME: dict[str, Parameter] = {p.name: p for p in RIG_PARAMETERS}


def defaults() -> dict[str, Any]:
    """The default value of every rig parameter."""
    return {p.name: p.value for p in RIG_PARAMETERS}


def resolve(values: Mapping[str, Any] | None = None, table: Mapping[str, Parameter] = PARAMETERS_BY_NAME
            ) -> dict[str, Any]:
    """Defaults overridden by ``values``, each checked against its allowed range.

    Raises ``ValueError`` naming the first unknown or out-of-range parameter.
    """
    result = {name: p.value for name, p in table.items()}
    for name, value in (values or {}).items():
        if name not in table:
            raise ValueError(f"unknown parameter {name!r}; known: {', '.join(table)}")
        result[name] = table[name].check(value)
    return result
