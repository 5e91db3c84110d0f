"""Performance metrics of a braking run, from the recorded results.

Every metric reads the true slip ``plant.slip`` (not the noisy measurement) and the reference
``reference.slip_ref``; "while ABS is active" means the rows where ``controller.abs_active`` is true.

* stopping distance [m] and time [s]: at the first row where ``plant.stopped`` is true (else the
  last row);
* slip error e = slip - slip_ref while ABS is active: RMS and mean;
* overshoot: the largest e while ABS is active (0 if the slip never exceeds the reference);
* settling time [s]: the time from the start of braking after which |e| stays within
  ``SETTLING_BAND`` until the ABS switches off (NaN if it never settles);
* brake-torque total variation: sum of |TB_k+1 - TB_k| [N.m] over the run - the chattering measure -
  and the same per second of braking [N.m/s].

:func:`speed_reached` gives the time and distance at which the car first reaches a stated speed
(:data:`LOW_SPEED`): a stopping time and distance that the standstill regularisation of the rig model
cannot touch (the rig's slip and friction fade out only below its v_eps, 1 m/s by default).

:func:`tracking_metrics` measures how the slip follows the reference (:data:`TRACKING_COLUMNS`:
convergence time, transient overshoot, steady-state error and fluctuation, the fraction of time
within the band, ...): the report's claims and the sweeps read them.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from controllers.parameters import V_MIN

#: Settling band on |slip - slip_ref| [-]: 0.02, i.e. 10 % of the paper's reference slip 0.2.
SETTLING_BAND = 0.02


@dataclass(frozen=True)
class Metrics:
    stopping_distance: float   # m
    stopping_time: float       # s
    slip_rms_error: float      # -
    slip_mean_error: float     # -
    overshoot: float           # -
    settling_time: float       # s
    torque_variation: float    # N.m
    torque_variation_rate: float  # N.m/s
    abs_active_time: float     # s

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


#: name -> (label, unit, format) for tables.
COLUMNS = {
    "stopping_distance": ("stopping distance", "m", "{:.3f}"),
    "stopping_time": ("stopping time", "s", "{:.3f}"),
    "slip_rms_error": ("slip RMS error (ABS on)", "-", "{:.4f}"),
    "slip_mean_error": ("slip mean error (ABS on)", "-", "{:+.4f}"),
    "overshoot": ("slip overshoot", "-", "{:.4f}"),
    "settling_time": (f"settling time (|e| < {SETTLING_BAND})", "s", "{:.3f}"),
    "torque_variation": ("brake torque total variation", "N.m", "{:.1f}"),
    "torque_variation_rate": ("total variation per second", "N.m/s", "{:.1f}"),
    "abs_active_time": ("ABS active", "s", "{:.3f}"),
}


#: The stated low speed of :func:`speed_reached` [m/s]: the default v_eps of the rig model, below which
#: its slip and friction fade out (a numerical regularisation of the standstill, not rig physics), so
#: that the time and distance to this speed do not depend on the regularisation (for v_eps <= 1 m/s).
LOW_SPEED = 1.0


def speed_reached(data: np.ndarray, speed: float = LOW_SPEED) -> tuple[float, float]:
    """(time [s] from the first row, distance [m]) at the first row where ``plant.vehicle_speed`` <=
    ``speed``, within the run (up to :func:`stop_row`); (NaN, NaN) if the car never gets that slow."""
    end = stop_row(data)
    below = np.flatnonzero(data["plant.vehicle_speed"][: end + 1] <= speed)
    if len(below) == 0:
        return math.nan, math.nan
    k = int(below[0])
    return float(data["time"][k] - data["time"][0]), float(data["plant.distance"][k])


def stop_row(data: np.ndarray) -> int:
    """Index of the first row where ``plant.stopped`` is true (else the last row): where a run ends."""
    stopped = np.flatnonzero(data["plant.stopped"]) if "plant.stopped" in (data.dtype.names or ()) else np.zeros(0, int)
    return int(stopped[0]) if len(stopped) else len(data) - 1


def compute(data: np.ndarray, band: float = SETTLING_BAND) -> Metrics:
    """Metrics of one run's structured results (fields ``time``, ``plant.*``, ``reference.*``,
    ``controller.*``)."""
    if len(data) == 0:
        raise ValueError("no results to measure")
    t = data["time"]
    end = stop_row(data)
    e = data["plant.slip"] - data["reference.slip_ref"]
    active = data["controller.abs_active"].astype(bool)
    active[end + 1:] = False
    torque = data["controller.brake_torque"][: end + 1]
    variation = float(np.abs(np.diff(torque)).sum()) if len(torque) > 1 else 0.0
    duration = float(t[end] - t[0])
    if active.any():
        ea = e[active]
        rms, mean, over = float(np.sqrt(np.mean(ea ** 2))), float(np.mean(ea)), float(max(ea.max(), 0.0))
        idx = np.flatnonzero(active)
        last = idx[-1]
        outside = np.flatnonzero(np.abs(e[idx[0]:last + 1]) >= band)
        if len(outside) == 0:
            settle = 0.0
        elif outside[-1] + idx[0] == last:
            settle = math.nan
        else:
            settle = float(t[idx[0] + outside[-1] + 1] - t[0])
        active_time = float(len(idx) * (t[1] - t[0])) if len(t) > 1 else 0.0
    else:
        rms = mean = over = settle = math.nan
        active_time = 0.0
    return Metrics(float(data["plant.distance"][end]), duration, rms, mean, over, settle, variation,
                   variation / duration if duration > 0 else math.nan, active_time)


def _cell(fmt: str, value: float) -> str:
    """``value`` in the column's format, or in 4 significant digits when that is longer than 12
    characters (a torque limit of 1e308 would otherwise print 309 digits)."""
    text = fmt.format(value)
    return text if len(text) <= 12 else f"{value:.4g}"


def table(rows: dict[str, Metrics]) -> str:
    """A plain text table: one column per run (e.g. per controller), one row per metric."""
    names = list(rows)
    width = max(len(f"{label} [{unit}]") for label, unit, _ in COLUMNS.values())
    cols = [max(12, len(n) + 2) for n in names]
    lines = [" " * width + "".join(n.rjust(c) for n, c in zip(names, cols))]
    for key, (label, unit, fmt) in COLUMNS.items():
        cells = [_cell(fmt, getattr(rows[n], key)) for n in names]
        lines.append(f"{label} [{unit}]".ljust(width) + "".join(v.rjust(c) for v, c in zip(cells, cols)))
    return "\n".join(lines)


# -- tracking of the reference (the report's and the sweeps' metrics beyond compute()) ----------
#: The initial transient excluded from the tracking metrics and the window of the transient
#: overshoot [s] (about 4x the PID's rise time to the settling band).
TRANSIENT = 0.3
#: Metrics of :func:`tracking_metrics`: name -> (label, unit, format).
TRACKING_COLUMNS: dict[str, tuple[str, str, str]] = {
    "reach_time": (f"convergence time (first |e| < {SETTLING_BAND})", "s", "{:.3f}"),
    "transient_overshoot": (f"transient overshoot (first {TRANSIENT:g} s)", "-", "{:.4f}"),
    "late_mean_error": ("steady-state error (mean e, 2nd half of ABS on)", "-", "{:+.4f}"),
    "late_std": ("fluctuation (std e, 2nd half of ABS on)", "-", "{:.4f}"),
    "tracking_fraction": (f"time within ±{SETTLING_BAND} after {TRANSIENT:g} s", "-", "{:.3f}"),
    "error_p90": (f"90th percentile of |e| after {TRANSIENT:g} s", "-", "{:.4f}"),
    "max_slip_active": ("largest slip while ABS on", "-", "{:.3f}"),
    "noise_std": ("std of the slip measurement noise", "-", "{:.4f}"),
    "time_to_low_speed": (f"stopping time to {LOW_SPEED:g} m/s", "s", "{:.3f}"),
    "distance_to_low_speed": (f"stopping distance to {LOW_SPEED:g} m/s", "m", "{:.3f}"),
}


def active_until_stop(data: np.ndarray) -> np.ndarray:
    """controller.abs_active, false from the row after :func:`stop_row` on."""
    active = data["controller.abs_active"].astype(bool).copy()
    active[stop_row(data) + 1:] = False
    return active


def tracking_metrics(data: np.ndarray, band: float = SETTLING_BAND) -> dict[str, float]:
    """The metrics of :data:`TRACKING_COLUMNS` of one run (true slip, while the ABS is active).

    * reach_time: from the start of braking to the first active sample with |e| < band (NaN: never);
    * transient_overshoot: max(e, 0) over the active samples of the first TRANSIENT seconds;
    * late_mean_error, late_std: mean and std of e over the second half (in time) of the ABS-active
      interval - the steady-state error and the fluctuation about it;
    * tracking_fraction: the fraction of active samples after TRANSIENT with |e| <= band;
    * error_p90: the 90th percentile of |e| over the same samples (the band the slip keeps 90 % of
      that time: the tracking criterion holds iff error_p90 <= band, up to ties);
    * max_slip_active: the largest slip while active (a locked wheel shows as ~1);
    * noise_std: std of slip_measured - slip over the run;
    * time_to_low_speed, distance_to_low_speed: :func:`speed_reached` at LOW_SPEED (the
      stop measured where the standstill regularisation cannot reach it).
    """
    t = data["time"]
    end = stop_row(data)
    slip = data["plant.slip"]
    e = slip - data["reference.slip_ref"]
    out = dict.fromkeys(TRACKING_COLUMNS, math.nan)
    out["noise_std"] = float(np.std(data["plant.slip_measured"][: end + 1] - slip[: end + 1]))
    out["time_to_low_speed"], out["distance_to_low_speed"] = speed_reached(data, LOW_SPEED)
    idx = np.flatnonzero(active_until_stop(data))
    if len(idx) == 0:
        return out
    t0 = t[0]
    ta, ea = t[idx], e[idx]
    inside = np.flatnonzero(np.abs(ea) < band)
    out["reach_time"] = float(ta[inside[0]] - t0) if len(inside) else math.nan
    early = ta - t0 <= TRANSIENT
    out["transient_overshoot"] = float(max(ea[early].max(), 0.0)) if early.any() else 0.0
    late = ta >= ta[0] + 0.5 * (ta[-1] - ta[0])
    out["late_mean_error"] = float(ea[late].mean())
    out["late_std"] = float(ea[late].std())
    after = ta - t0 >= TRANSIENT
    if after.any():
        out["tracking_fraction"] = float(np.mean(np.abs(ea[after]) <= band))
        out["error_p90"] = float(np.percentile(np.abs(ea[after]), 90.0))
    out["max_slip_active"] = float(slip[idx].max())
    return out


# -- roads that change (the mu-jump tests; docs/MODEL.md, "Roads that change") -------------------
#: A wheel counts as locked while its true slip is at least LOCK_SLIP and the car is faster than
#: JUMP_END_SPEED (below it the ABS is off by design and a full brake may lock the wheel).
LOCK_SLIP = 0.9
#: End of the measured stop [m/s]: where the controllers switch the ABS off (controllers.switch), also
#: the end of the ideal stop (cosim.engines.ideal.END_SPEED).
JUMP_END_SPEED = V_MIN
#: The slip has recovered after a change once |slip - slip_ref| <= SETTLING_BAND has held this long [s].
RECOVERY_HOLD = 0.05
#: Metrics of :func:`jump_metrics`: name -> (label, unit, format).
JUMP_COLUMNS: dict[str, tuple[str, str, str]] = {
    "lock_time": (f"wheel locked (slip >= {LOCK_SLIP:g} above {JUMP_END_SPEED:g} m/s)", "s", "{:.3f}"),
    "change_speed": ("car speed at the change", "m/s", "{:.2f}"),
    "peak_slip_after": ("peak slip after the change", "-", "{:.3f}"),
    "recovery_time": (f"time to recover ±{SETTLING_BAND} after the change", "s", "{:.3f}"),
    "decel_before": ("mean deceleration before the change", "m/s2", "{:.2f}"),
    "decel_after": (f"mean deceleration after it (to {JUMP_END_SPEED:g} m/s)", "m/s2", "{:.2f}"),
    "distance": (f"distance to {JUMP_END_SPEED:g} m/s", "m", "{:.3f}"),
    "utilisation": ("adhesion utilisation (ideal distance / distance)", "-", "{:.3f}"),
    "utilisation_before": ("utilisation before the change (deceleration / ideal's)", "-", "{:.3f}"),
    "utilisation_after": ("utilisation after the change (deceleration / ideal's)", "-", "{:.3f}"),
}

#: Every metric this module computes (compute's, the tracking and the mu-jump metrics): name -> (label,
#: unit, format), the table the sweep's schema and pictures label their columns from.
ALL_COLUMNS: dict[str, tuple[str, str, str]] = {**COLUMNS, **TRACKING_COLUMNS, **JUMP_COLUMNS}


def change_row(data: np.ndarray) -> int | None:
    """The first row whose road segment differs from the first row's (the plant brakes on the new road
    from that row's step on), or None: a run without a ``road`` component or without a change."""
    if "road.segment" not in (data.dtype.names or ()):
        return None
    moved = np.flatnonzero(data["road.segment"] != data["road.segment"][0])
    return int(moved[0]) if len(moved) else None


def _recovery(t: np.ndarray, e: np.ndarray, start: int, end: int, band: float) -> float:
    """Time from row ``start`` to the first row after which |e| <= band holds for RECOVERY_HOLD (or up
    to row ``end``); NaN if never."""
    inside = np.abs(e[start:end + 1]) <= band
    run_start = None
    for i, ok in enumerate(inside):
        k = start + i
        if not ok:
            run_start = None
            continue
        if run_start is None:
            run_start = k
        if t[k] - t[run_start] >= RECOVERY_HOLD - 1e-12 or k == end:
            return float(t[run_start] - t[start])
    return math.nan


def _phase_decelerations(t0: float, v0: float, tc: float, vc: float, t1: float, v1: float) -> tuple[float, float]:
    before = (v0 - vc) / (tc - t0) if tc > t0 else math.nan
    after = (vc - v1) / (t1 - tc) if t1 > tc else math.nan
    return before, after


def jump_metrics(data: np.ndarray, ideal=None, band: float = SETTLING_BAND,
                 end_speed: float = JUMP_END_SPEED) -> dict[str, float]:
    """The mu-jump metrics of :data:`JUMP_COLUMNS` of one run (true slip; the first road change).

    * lock_time: time with slip >= LOCK_SLIP while the car is faster than ``end_speed`` (0: no lock);
    * change_speed: the car's speed at :func:`change_row`;
    * peak_slip_after: the largest slip from the change until the car is at ``end_speed``;
    * recovery_time: from the change to the first row from which |slip - slip_ref| <= ``band`` holds
      for RECOVERY_HOLD (NaN: never, before ``end_speed``);
    * decel_before, decel_after: the mean deceleration (speed lost / time) from the start to the
      change and from the change to ``end_speed``;
    * distance: the distance to ``end_speed``;
    * with ``ideal`` (a :class:`cosim.engines.ideal.IdealStop` of the same plant and road):
      utilisation = the ideal's distance to ``end_speed`` / this run's (1: the ideal stop; it is the
      adhesion utilisation of the whole stop), and per phase the mean deceleration over the ideal's
      in the same phase (the ideal crosses the change at the same place, at another time).

    A run without a change gets NaN for every per-change metric; without ``ideal``, NaN utilisation.
    """
    out = dict.fromkeys(JUMP_COLUMNS, math.nan)
    t, v, slip = data["time"], data["plant.vehicle_speed"], data["plant.slip"]
    fast = np.flatnonzero(v <= end_speed)
    end = int(fast[0]) if len(fast) else len(data) - 1
    step = float(t[1] - t[0]) if len(t) > 1 else 0.0
    out["lock_time"] = float(np.count_nonzero(slip[:end] >= LOCK_SLIP) * step)
    if len(fast):
        out["distance"] = float(data["plant.distance"][end])
    k = change_row(data)
    if k is not None and k < end:
        out["change_speed"] = float(v[k])
        out["peak_slip_after"] = float(slip[k:end + 1].max())
        out["recovery_time"] = _recovery(t, slip - data["reference.slip_ref"], k, end, band)
        out["decel_before"], out["decel_after"] = _phase_decelerations(t[0], v[0], t[k], v[k], t[end], v[end])
    if ideal is not None and len(fast):
        out["utilisation"] = ideal.stop_distance / out["distance"]
        if k is not None and k < end:
            tc = ideal.time_at_distance(float(data["plant.distance"][k]))
            before, after = _phase_decelerations(ideal.time[0], ideal.speed[0], tc, ideal.speed_at_time(tc),
                                                 ideal.stop_time, ideal.end_speed)
            out["utilisation_before"] = out["decel_before"] / before
            out["utilisation_after"] = out["decel_after"] / after
    return out
