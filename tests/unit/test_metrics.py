"""cosim.metrics.compute on small synthetic runs whose metrics are worked out by hand.

The time step is h = 0.125 s (a binary fraction, so the times are exact). The definitions are those of
the module docstring of cosim/metrics.py: stop at the first ``plant.stopped`` row (else the last row);
the error e = plant.slip - reference.slip_ref over the rows where ``controller.abs_active`` is true up to
that stop; overshoot max(e, 0); settling time from t_0 to the first row after the last |e| >= band
(band 0.02; 0 if never outside, NaN if the last active row is outside); total variation
sum |TB_k+1 - TB_k| up to the stop, and per second of braking.
"""
import math

import numpy as np
import pytest

from cosim import metrics

H = 0.125
FIELDS = [("time", np.float64), ("plant.slip", np.float64), ("plant.distance", np.float64),
          ("plant.stopped", np.bool_), ("reference.slip_ref", np.float64),
          ("controller.brake_torque", np.float64), ("controller.abs_active", np.bool_)]


def run(slip, torque, active, stopped, distance=None, ref=0.2):
    n = len(slip)
    data = np.zeros(n, dtype=FIELDS)
    data["time"] = np.arange(n) * H
    data["plant.slip"] = slip
    data["reference.slip_ref"] = ref
    data["controller.brake_torque"] = torque
    data["controller.abs_active"] = active
    data["plant.stopped"] = stopped
    data["plant.distance"] = np.arange(n) * 1.5 if distance is None else distance
    return data


#: 11 rows. ABS on at rows 2..9, the car stops at row 8 (rows 9, 10 are after the stop and must not
#: count, nor must the inactive rows 0, 1, whose errors are huge).
#: error e at rows 2..8: 0.1, -0.05, 0.03, 0.01, -0.01, 0.005, 0.0
ERRORS = [0.1, -0.05, 0.03, 0.01, -0.01, 0.005, 0.0]
BASE = run(slip=[0.9, 0.9] + [0.2 + e for e in ERRORS] + [0.9, 0.9],
           torque=[0, 1, 3, 2, 2, 5, 5, 4, 4, 100, 0],
           active=[False, False] + [True] * 8 + [False],
           stopped=[False] * 8 + [True] * 3)


def test_stopping_distance_and_time_at_the_first_stopped_row():
    m = metrics.compute(BASE)
    assert m.stopping_time == 8 * H == 1.0
    assert m.stopping_distance == 8 * 1.5


def test_error_statistics_while_active_up_to_the_stop():
    m = metrics.compute(BASE)
    e = np.array([(0.2 + x) - 0.2 for x in ERRORS])          # the same rounding as the data
    # by hand: sum e = 0.085, sum e^2 = 0.01 + 0.0025 + 0.0009 + 0.0001 + 0.0001 + 0.000025 + 0 = 0.013625
    assert m.slip_mean_error == pytest.approx(0.085 / 7, rel=1e-12)
    assert m.slip_rms_error == pytest.approx(math.sqrt(0.013625 / 7), rel=1e-12)
    assert m.slip_mean_error == pytest.approx(e.mean(), rel=1e-15)
    assert m.overshoot == pytest.approx(0.1, rel=1e-12)
    assert m.abs_active_time == 7 * H


def test_settling_time_with_the_documented_band():
    """|e| >= 0.02 at rows 2, 3, 4 (0.1, 0.05, 0.03), inside from row 5 on: settled at t_5."""
    assert metrics.SETTLING_BAND == 0.02
    assert metrics.compute(BASE).settling_time == 5 * H
    # a wider band (0.04): row 4 (0.03) is inside, the last outside is row 3 -> t_4
    assert metrics.compute(BASE, band=0.04).settling_time == 4 * H
    # a band wider than every error: never outside -> 0
    assert metrics.compute(BASE, band=0.5).settling_time == 0.0


def test_torque_total_variation_up_to_the_stop():
    """|1-0| + |3-1| + |2-3| + 0 + |5-2| + 0 + |4-5| + 0 = 8 N.m over rows 0..8 (the jump to 100 at
    row 9 is after the stop), 8 N.m / 1 s of braking."""
    m = metrics.compute(BASE)
    assert m.torque_variation == 8.0
    assert m.torque_variation_rate == 8.0 / 1.0


def test_never_stopped_uses_the_last_row():
    data = BASE.copy()
    data["plant.stopped"] = False
    m = metrics.compute(data)
    assert m.stopping_time == 10 * H
    assert m.stopping_distance == 10 * 1.5
    # now rows 9 (error 0.7, active) counts: overshoot and the torque jumps 4 -> 100 -> 0
    assert m.overshoot == pytest.approx(0.7, rel=1e-12)
    assert m.torque_variation == 8.0 + 96.0 + 100.0
    assert m.abs_active_time == 8 * H
    # the last active row (9) is outside the band: never settles
    assert math.isnan(m.settling_time)


def test_slip_never_above_the_reference_gives_zero_overshoot():
    data = run(slip=[0.0, 0.1, 0.15, 0.19, 0.19], torque=[0, 1, 1, 1, 1], active=[False, True, True, True, True],
               stopped=[False] * 4 + [True])
    m = metrics.compute(data)
    assert m.overshoot == 0.0
    # e = -0.1, -0.05, -0.01, -0.01 (the stop row is included)
    assert m.slip_mean_error == pytest.approx(-0.17 / 4, rel=1e-12)
    assert m.settling_time == 3 * H          # last |e| >= 0.02 is row 2


def test_abs_never_active():
    data = run(slip=[0.0, 0.05, 0.1], torque=[0.0, 2.0, 2.0], active=[False] * 3, stopped=[False, False, True])
    m = metrics.compute(data)
    assert math.isnan(m.slip_rms_error) and math.isnan(m.slip_mean_error)
    assert math.isnan(m.overshoot) and math.isnan(m.settling_time)
    assert m.abs_active_time == 0.0
    assert m.torque_variation == 2.0 and m.torque_variation_rate == 2.0 / (2 * H)
    assert m.stopping_time == 2 * H


def test_empty_run_is_refused():
    with pytest.raises(ValueError):
        metrics.compute(np.zeros(0, dtype=FIELDS))


def test_table_lists_every_metric_per_run():
    text = metrics.table({"a": metrics.compute(BASE), "bb": metrics.compute(BASE, band=0.04)})
    lines = text.splitlines()
    assert lines[0].split() == ["a", "bb"]
    assert len(lines) == 1 + len(metrics.COLUMNS)
    assert lines[1].startswith("stopping distance [m]") and lines[1].split()[-2:] == ["12.000", "12.000"]
    settling = next(line for line in lines if line.startswith("settling time"))
    assert settling.split()[-2:] == ["0.625", "0.500"]


def _with_speed(data, speed):
    out = np.zeros(len(data), dtype=data.dtype.descr + [("plant.vehicle_speed", np.float64)])
    for name in data.dtype.names:
        out[name] = data[name]
    out["plant.vehicle_speed"] = speed
    return out


def test_speed_reached_is_the_first_row_at_or_below_the_speed():
    # speeds 5, 4, ..., the first row <= 1 m/s is row 4 (speed exactly 1): t = 4 h, distance 4 * 1.5
    data = _with_speed(BASE, [5.0, 4.0, 3.0, 2.0, 1.0, 0.5, 0.2, 0.1, 0.0, 0.0, 0.0])
    assert metrics.LOW_SPEED == 1.0
    assert metrics.speed_reached(data) == (4 * H, 4 * 1.5)
    assert metrics.speed_reached(data, 2.5) == (3 * H, 3 * 1.5)


def test_speed_reached_looks_only_up_to_the_stop():
    # the car stops at row 8 (BASE) still above 0.05 m/s: never reached within the run
    data = _with_speed(BASE, [5.0, 4.0, 3.0, 2.0, 1.0, 0.5, 0.2, 0.1, 0.08, 0.0, 0.0])
    t, d = metrics.speed_reached(data, 0.05)
    assert math.isnan(t) and math.isnan(d)
