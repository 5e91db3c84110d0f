"""The road under the wheel: surfaces along the distance the car travels (or along time).

A profile is a sequence of at most :data:`MAX_SEGMENTS` segments. Segment 1 lies under the wheel from
the start; segment k >= 2 takes over at ``start_k`` (a distance [m] or, with ``position = "time"``,
a time [s]), either at once (``ramp_k = 0``: a step) or along a ramp of length ``ramp_k`` over which
the road factor moves linearly from segment k-1's to segment k's. The road factor of a segment is
its surface's factor (:data:`plant.friction.ROAD_CONDITIONS`: dry 1, wet 0.684, snow 0.162, ice
0.043) times its ``scale_k`` in (0, 1]: the factor on h(vr) of the LuGre model (8), or on the whole
Inteco curve (7) (docs/MODEL.md, "Roads that change").

Every parameter is a number or a choice (an FMI Integer in the FMU), so a profile is set from an
SSV in every engine: no String. :func:`parse` reads the command line's readable form
(``dry:0,ice:12``) into these parameters, :func:`describe` writes it back.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from .friction import ROAD_CONDITIONS
from .parameters import CHOSEN, Parameter, resolve

__all__ = ["MAX_SEGMENTS", "POSITIONS", "ROAD_PARAMETERS", "PARAMETERS_BY_NAME", "OUTPUTS", "Segment",
           "Profile", "Road", "parse", "describe", "factor"]

#: The most segments a profile can have (the FMU declares this many).
MAX_SEGMENTS = 8
#: What a profile runs along: the car's travelled distance [m] (the plant's ``distance``) or time [s].
POSITIONS = ("distance", "time")
#: Longest profile position [m or s]: far beyond any stop of the rig (70 km/h on ice: ~120 m, 12 s).
MAX_POSITION = 1e6
#: Smallest segment scale (ice at this scale, 4.3e-5, stays above the rig's MIN_ROAD_FACTOR).
MIN_SCALE = 1e-3

#: Description of the plant's and the reference's input ``road_factor`` (a road profile's output).
ROAD_INPUT = ("road under the wheel, a factor on the road parameter's surface (1: that surface; a road "
              "profile's road_factor); the plant takes [1e-5, 1], the reference [1e-5, 2]")

#: Road outputs: name -> (unit, description).
OUTPUTS: dict[str, tuple[str, str]] = {
    "road_factor": ("1", "road factor under the wheel: the surface's factor times its scale"),
    "segment": ("", "the segment under the wheel (1 = the first; during a ramp, the one it leads to)"),
}


def _segment_parameters(k: int) -> tuple[Parameter, ...]:
    where = "" if k == 1 else f" (from start_{k})"
    out = [Parameter(f"surface_{k}", "dry", "", CHOSEN, f"surface of segment {k}{where}",
                     choices=tuple(ROAD_CONDITIONS)),
           Parameter(f"scale_{k}", 1.0, "1", CHOSEN, f"factor on the surface of segment {k}",
                     low=MIN_SCALE, low_inclusive=True, high=1.0)]
    if k > 1:
        out += [Parameter(f"start_{k}", 0.0, "", CHOSEN,
                          f"where the change to segment {k} begins (a distance [m], or a time [s] with "
                          f"position = time); at least where the change to segment {k - 1} ends",
                          low=0.0, low_inclusive=True, high=MAX_POSITION),
                Parameter(f"ramp_{k}", 0.0, "", CHOSEN,
                          f"length of the change to segment {k} (0: a step) [m, or s with position = time]",
                          low=0.0, low_inclusive=True, high=MAX_POSITION)]
    return tuple(out)


#: Every parameter of a road profile.
ROAD_PARAMETERS: tuple[Parameter, ...] = (
    Parameter("position", "distance", "", CHOSEN,
              "what the profile runs along: the car's travelled distance (input distance) or time",
              choices=POSITIONS),
    Parameter("segments", 1, "", CHOSEN, "number of segments in use (1 = one surface all along)",
              low=1, low_inclusive=True, high=MAX_SEGMENTS),
    *(p for k in range(1, MAX_SEGMENTS + 1) for p in _segment_parameters(k)),
)
PARAMETERS_BY_NAME: dict[str, Parameter] = {p.name: p for p in ROAD_PARAMETERS}


def factor(surface: str, scale: float = 1.0) -> float:
    """The road factor of ``surface`` (a name of :data:`ROAD_CONDITIONS`) times ``scale``."""
    return ROAD_CONDITIONS[surface] * scale


@dataclass(frozen=True)
class Segment:
    """One segment: its surface and scale, and where the change to it begins and how long it takes."""

    surface: str
    scale: float = 1.0
    start: float = 0.0
    ramp: float = 0.0

    @property
    def factor(self) -> float:
        return factor(self.surface, self.scale)


class Profile:
    """The road factor along a position, from segments (the first one's start and ramp are unused).

    ``factor_at(x)`` is the first segment's factor before ``start_2``; during the ramp of segment k it
    is the linear interpolation from segment k-1's factor (at ``start_k``) to segment k's (at
    ``start_k + ramp_k``); after it, segment k's factor. A step (ramp 0) takes effect at ``start_k``.
    """

    def __init__(self, segments: list[Segment], position: str = "distance"):
        if not segments:
            raise ValueError("a road profile needs at least one segment")
        if len(segments) > MAX_SEGMENTS:
            raise ValueError(f"segments = {len(segments)} is out of range: a profile has at most {MAX_SEGMENTS}")
        end = 0.0
        for k, seg in enumerate(segments[1:], start=2):
            if seg.start < end:
                raise ValueError(f"start_{k} = {seg.start:g} is out of range: must be >= {end:g}, where the "
                                 f"change to segment {k - 1} ends (segments in order along the road)")
            end = seg.start + seg.ramp
        self.segments = tuple(segments)
        self.position = position
        self.factors = tuple(s.factor for s in segments)

    def index(self, x: float) -> int:
        """The segment under ``x`` (0-based; during a ramp, the segment it leads to)."""
        k = 0
        for i in range(1, len(self.segments)):
            if x >= self.segments[i].start:
                k = i
        return k

    def factor_at(self, x: float) -> float:
        """The road factor at position ``x`` (see the class docstring)."""
        return self.at(x)[0]

    def at(self, x: float) -> tuple[float, int]:
        """(road factor, segment index) at position ``x``: one search for both."""
        k = self.index(x)
        seg = self.segments[k]
        if k == 0 or seg.ramp == 0.0 or x >= seg.start + seg.ramp:
            return self.factors[k], k
        w = (x - seg.start) / seg.ramp
        return self.factors[k - 1] + w * (self.factors[k] - self.factors[k - 1]), k

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any] | None = None) -> "Profile":
        """The profile of a parameter set (:data:`ROAD_PARAMETERS`; each value checked)."""
        p = resolve(params, PARAMETERS_BY_NAME)
        segments = [Segment(p[f"surface_{k}"], p[f"scale_{k}"], p.get(f"start_{k}", 0.0), p.get(f"ramp_{k}", 0.0))
                    for k in range(1, p["segments"] + 1)]
        return cls(segments, p["position"])

    def parameters(self) -> dict[str, Any]:
        """The parameter values of this profile (the segments in use; the rest stay at their defaults)."""
        out: dict[str, Any] = {"position": self.position, "segments": len(self.segments)}
        for k, seg in enumerate(self.segments, start=1):
            out[f"surface_{k}"], out[f"scale_{k}"] = seg.surface, seg.scale
            if k > 1:
                out[f"start_{k}"], out[f"ramp_{k}"] = seg.start, seg.ramp
        return out


class Road:
    """The road as a sampled block (the evaluate/commit cycle of the other blocks, no state).

    Input: the car's travelled distance [m] and the time [s]; outputs :data:`OUTPUTS`.
    """

    PARAMETERS = PARAMETERS_BY_NAME

    def __init__(self, params: Mapping[str, Any] | None = None):
        self.profile = Profile.from_parameters(params)
        self.params = self.profile.parameters()
        self.evaluate(0.0, 0.0)

    def evaluate(self, distance: float, time: float = 0.0) -> tuple[float, int]:
        """(road_factor, segment) at ``distance`` [m] and ``time`` [s]; NaN/inf raise ``ValueError``."""
        if not (math.isfinite(distance) and math.isfinite(time)):
            raise ValueError(f"distance = {distance!r}, time = {time!r}: the road's position must be finite")
        x = time if self.profile.position == "time" else distance
        self.road_factor, k = self.profile.at(x)
        self.segment = k + 1
        return self.road_factor, self.segment

    def commit(self) -> None:
        """No state to advance."""

    def outputs(self) -> dict[str, float]:
        return {"road_factor": self.road_factor, "segment": self.segment}


def parse(text: str) -> Profile:
    """A profile from its readable form: comma-separated ``SURFACE[*SCALE]:START[+RAMP]`` entries.

    ``dry:0,ice:12`` is dry asphalt, then ice from 12 m on (a step); ``snow:0,dry:8+2`` ramps from
    snow to dry between 8 and 10 m; ``dry*0.5:0,dry:1.5s`` runs along time (a unit ``s`` on every
    non-zero position; ``m`` or none: metres). The first entry must start at 0. ValueError names the
    entry.
    """
    entries = [e.strip() for e in str(text).split(",") if e.strip()]
    if not entries:
        raise ValueError(f"--road {text!r}: no segment (expected e.g. dry:0,ice:12)")
    segments, units = [], set()
    for i, entry in enumerate(entries):
        segment, unit = _entry(entry, text)
        if i == 0 and segment.start != 0.0:
            raise ValueError(f"--road {text!r}: the first segment {entry!r} must start at 0")
        units.add(unit)
        segments.append(segment)
    if len(units - {""}) > 1:
        raise ValueError(f"--road {text!r}: positions mix metres and seconds; give every position in one "
                         f"(a bare number is metres)")
    position = "time" if "s" in units else "distance"
    try:
        return Profile(segments, position)
    except ValueError as error:
        raise ValueError(f"--road {text!r}: {error}") from None


def _entry(entry: str, text: str) -> tuple[Segment, str]:
    """One ``SURFACE[*SCALE]:START[+RAMP]`` entry and its position unit ("m", "s", or "" when every
    position of it is 0)."""
    usage = "SURFACE[*SCALE]:START[+RAMP], e.g. ice:12 or snow*0.8:10+2"
    if entry.count(":") != 1:
        raise ValueError(f"--road {text!r}: entry {entry!r} is not {usage}")
    what, where = entry.split(":")
    surface, _, scale_text = what.partition("*")
    surface = surface.strip()
    if surface not in ROAD_CONDITIONS:
        raise ValueError(f"--road {text!r}: surface {surface!r} is not allowed: must be one of "
                         + ", ".join(ROAD_CONDITIONS))
    start_text, _, ramp_text = where.partition("+")
    # the unit of each non-zero position: its own (m or s), else metres; a bare 0 fits either
    units = {t.strip()[-1] if t.strip()[-1] in "ms" else "m" for t in (start_text, ramp_text)
             if t.strip() and t.strip().rstrip("ms") not in ("0", "0.0")}
    try:
        scale = float(scale_text) if scale_text else 1.0
        start = float(start_text.strip().rstrip("ms") or "nan")
        ramp = float(ramp_text.strip().rstrip("ms")) if ramp_text else 0.0
    except ValueError:
        raise ValueError(f"--road {text!r}: entry {entry!r} is not {usage}") from None
    checks = (("scale", scale, PARAMETERS_BY_NAME["scale_1"]), ("start", start, PARAMETERS_BY_NAME["start_2"]),
              ("ramp", ramp, PARAMETERS_BY_NAME["ramp_2"]))
    for label, value, parameter in checks:
        try:
            parameter.check(value)
        except ValueError:
            raise ValueError(f"--road {text!r}: {label} of {entry!r} = {value:g} is out of range: must be "
                             f"{parameter.allowed()}") from None
    if len(units) > 1:
        raise ValueError(f"--road {text!r}: entry {entry!r} mixes metres and seconds")
    return Segment(surface, scale, start, ramp), units.pop() if units else ""


def describe(profile: Profile) -> str:
    """The readable form of ``profile`` (what :func:`parse` reads)."""
    unit = "s" if profile.position == "time" else ""
    parts = []
    for seg in profile.segments:
        scale = "" if seg.scale == 1.0 else f"*{seg.scale:g}"
        ramp = f"+{seg.ramp:g}{unit}" if seg.ramp else ""
        parts.append(f"{seg.surface}{scale}:{seg.start:g}{unit}{ramp}")
    return ",".join(parts)
