"""The plain-Python closed loop (cosim/engines/core_loop.py): the paper's experiment (70 km/h, section V),
the Jacobi and Gauss-Seidel conventions of the module docstring, and the low-speed default.

Where the numbers come from:
* the slip bands are MEASURED with this loop (default parameters, no noise) and asserted with a
  margin of 0.005 on each side: 2.5 % of the 0.2 reference, small against what a broken law gives
  (a wrong sign or a stale torque moves the slip by more than 0.05), large enough for rounding and
  for small changes of the plant core's integrator, which is developed in parallel;
* the conventions are checked by replaying the recorded inputs through fresh components;
* the v_min measurement repeats the table of controllers/switch.py.
"""
import functools
import math

import numpy as np
import pytest

from cosim.engines.core_loop import make_controller, record_dtype, run
from controllers.reference import Reference
from plant.system import OUTPUTS as PLANT_OUTPUTS

CONTROLLERS = ("pid", "gpid", "smc", "gsmc")
ALGORITHMS = ("jacobi", "gauss-seidel")
MARGIN = 0.005

#: End of the initial transient per controller [s]: PID and GPID enter 0.2 +- 0.01 after 0.09 and
#: 0.12 s; the sliding-mode laws reach slowly with the paper's eta = 1.2 1/s and delta = 0.2
#: (|s| falls at about (1 - A c) eta s / (|s| + delta)): SMC enters +-0.01 after 0.79 s, GSMC
#: (whose s counts the error twice) after 0.50 s.
TRANSIENT = {"pid": 0.2, "gpid": 0.2, "smc": 1.0, "gsmc": 0.6}

#: Measured band of lambda - lambda_R while the ABS is active after the transient (no margin).
#: GPID limit-cycles (see controllers.switch); SMC keeps the steady-state error its slow boundary
#: layer leaves, GSMC almost none (as the paper claims, section V-A).
BANDS = {
    ("constant", "pid", "jacobi"): (-0.0271, 0.0183),
    ("constant", "pid", "gauss-seidel"): (-0.0084, -0.0081),
    ("constant", "gpid", "jacobi"): (-0.0046, 0.0830),
    ("constant", "gpid", "gauss-seidel"): (-0.0034, 0.0771),
    ("constant", "smc", "jacobi"): (-0.0036, -0.0010),
    ("constant", "smc", "gauss-seidel"): (-0.0036, -0.0010),
    ("constant", "gsmc", "jacobi"): (-0.0040, 0.0000),
    ("constant", "gsmc", "gauss-seidel"): (-0.0040, 0.0000),
    ("velocity", "pid", "jacobi"): (-0.0256, 0.0190),
    ("velocity", "pid", "gauss-seidel"): (-0.0086, -0.0079),
    ("velocity", "gpid", "jacobi"): (-0.0104, 0.0789),
    ("velocity", "gpid", "gauss-seidel"): (-0.0073, 0.0722),
    ("velocity", "smc", "jacobi"): (-0.0356, -0.0129),
    ("velocity", "smc", "gauss-seidel"): (-0.0357, -0.0131),
    ("velocity", "gsmc", "jacobi"): (-0.0195, -0.0026),
    ("velocity", "gsmc", "gauss-seidel"): (-0.0195, -0.0027),
}


@functools.lru_cache(maxsize=None)
def simulate(controller, reference="constant", algorithm="jacobi", v_min=None, noise=0.0):
    params = None if v_min is None else {"v_min": v_min}
    plant = {"noise_power": noise} if noise else None
    return run(controller, reference, plant_params=plant, controller_params=params, algorithm=algorithm,
               stop_time=10.0)


def band(r, controller):
    t, act = r["time"], r["controller.abs_active"]
    err = r["plant.slip"] - r["reference.slip_ref"]
    m = (t >= TRANSIENT[controller]) & act
    return err[m].min(), err[m].max()


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("reference", ["constant", "velocity"])
def test_paper_experiment(reference, controller, algorithm):
    """70 km/h, lambda_R = 0.2 or lambda*(V), no noise: the car stops well before 10 s (about 2.3 s);
    the slip stays in the measured band after the transient while the ABS is active; the wheel
    does not lock (slip < 0.9) before the low-speed switch; the switch acts once, near v_min."""
    r = simulate(controller, reference, algorithm)
    t, act, v = r["time"], r["controller.abs_active"], r["plant.vehicle_speed"]
    assert r["plant.stopped"][-1] and t[-1] < 3.0
    assert r["plant.vehicle_speed"][-1] <= 0.01
    lo, hi = band(r, controller)
    want_lo, want_hi = BANDS[(reference, controller, algorithm)]
    print(f"{reference} {controller} {algorithm}: band [{lo:+.4f}, {hi:+.4f}], stop {t[-1]:.3f} s, "
          f"distance {r['plant.distance'][-1]:.3f} m")
    assert want_lo - MARGIN <= lo and hi <= want_hi + MARGIN
    assert r["plant.slip"][act].max() < 0.9
    first_off = np.argmin(act)
    assert act[:first_off].all() and not act[first_off:].any()          # latched
    assert 2.9 < v[first_off] < 3.0                                      # v_min = 3 m/s, 1 ms steps
    torque = r["controller.brake_torque"]
    assert np.isfinite(torque).all() and torque.min() >= 0.0 and torque.max() <= 9.03
    assert (torque[first_off:] == 9.03).all()


def test_record_layout():
    """Field ``time`` first, then every plant output, the reference and the controller outputs;
    t = k h exactly from t = 0; one row per communication point up to the stop."""
    r = simulate("gsmc")
    names = r.dtype.names
    assert names[0] == "time"
    assert names == record_dtype().names
    for n in PLANT_OUTPUTS:
        assert f"plant.{n}" in names
    for n in ("reference.slip_ref", "reference.mu_peak", "controller.brake_torque", "controller.abs_active",
              "controller.slip_predicted", "controller.sliding_variable", "plant.slip", "plant.distance"):
        assert n in names
    assert r.dtype["plant.stopped"] == np.bool_ and r.dtype["controller.abs_active"] == np.bool_
    k = np.arange(len(r))
    assert (r["time"] == k * 1e-3).all()
    assert r["plant.stopped"].sum() == 1 and r["plant.stopped"][-1]


def test_stop_time_ends_the_run():
    """Without reaching standstill the run ends at stop_time: rows t = 0, 1, ..., 50 ms (51 rows)."""
    r = run("pid", stop_time=0.05)
    assert len(r) == 51 and r["time"][-1] == pytest.approx(0.05) and not r["plant.stopped"][-1]


def replay(r, controller, algorithm):
    """Feed the recorded controller inputs through a fresh controller, as the loop should have."""
    ctrl = make_controller(controller)
    out = []
    for row in r:
        out.append(ctrl.evaluate(row["plant.slip_measured"], row["reference.slip_ref"],
                                 row["plant.omega1_measured"], row["plant.omega2_measured"],
                                 row["plant.vehicle_speed"]))
        ctrl.commit()
    return np.array(out)


@pytest.mark.parametrize("controller", ["gpid", "smc"])
def test_gauss_seidel_convention(controller):
    """Gauss-Seidel: r_k = R(V_k); u_k = C(y_k, r_k) is recorded at row k and applied over
    [t_k, t_{k+1}], so the plant reports it as brake_torque_applied at row k + 1."""
    r = simulate(controller, "velocity", "gauss-seidel")
    ref = Reference({"mode": "velocity"})
    expected_ref = [ref.evaluate(v)[0] for v in r["plant.vehicle_speed"]]
    assert np.array_equal(r["reference.slip_ref"], expected_ref)
    u = r["controller.brake_torque"]
    assert np.array_equal(replay(r, controller, "gauss-seidel"), u)
    assert np.array_equal(r["plant.brake_torque_applied"][1:], u[:-1])
    # t = 0: the plant (no feedthrough) left initialization with its input at the start value 0
    assert r["plant.brake_torque_applied"][0] == 0.0


@pytest.mark.parametrize("controller", ["gpid", "smc"])
def test_jacobi_convention(controller):
    """Jacobi: r_k = R(V_{k-1}) (r_0 = R(V_0)); the controller computes u_k = C(y_k, r_k) at step k,
    which the master reads at t_{k+1} (row k + 1); the plant applies u_{k-1} over [t_k, t_{k+1}]
    (u_0 over the first two steps)."""
    r = simulate(controller, "velocity", "jacobi")
    ref = Reference({"mode": "velocity"})
    v = r["plant.vehicle_speed"]
    expected_ref = [ref.evaluate(v[0])[0]] + [ref.evaluate(x)[0] for x in v[:-1]]
    assert np.array_equal(r["reference.slip_ref"], expected_ref)
    u = r["controller.brake_torque"]
    computed = replay(r, controller, "jacobi")
    assert u[0] == computed[0] and np.array_equal(u[1:], computed[:-1])
    assert np.array_equal(r["plant.brake_torque_applied"][1:], u[:-1])
    assert u[1] == u[0]


def test_algorithms_differ_by_the_delay_only():
    """Same start (row 0 identical), different afterwards: Jacobi has one more sample of delay."""
    j, g = simulate("pid", "constant", "jacobi"), simulate("pid", "constant", "gauss-seidel")
    assert j[0] == g[0]
    assert not np.array_equal(j["plant.slip"][:200], g["plant.slip"][:200])


def test_v_min_default_above_measured_loss():
    """Repeats the measurement of controllers/switch.py with the ABS never off (v_min = 0): the
    highest speed below 10 m/s with |lambda - 0.2| > 0.03 is below 2.5 m/s for PID (Jacobi: 2.31)
    and below 1 m/s for SMC and GSMC, so the default 3 m/s keeps every regular law in control;
    GPID loses 0.03 already above 6 m/s (limit cycle, documented)."""
    loss = {}
    for controller in CONTROLLERS:
        for algorithm in ALGORITHMS:
            r = simulate(controller, "constant", algorithm, v_min=0.0)
            v = r["plant.vehicle_speed"]
            bad = (v < 10.0) & (np.abs(r["plant.slip"] - 0.2) > 0.03)
            loss[controller, algorithm] = v[bad].max() if bad.any() else 0.0
            assert r["plant.stopped"][-1]
    print({k: round(x, 2) for k, x in loss.items()})
    assert 1.5 < loss["pid", "jacobi"] < 2.5
    assert loss["pid", "gauss-seidel"] < 2.0
    for c in ("smc", "gsmc"):
        for a in ALGORITHMS:
            assert loss[c, a] < 1.0
    assert min(loss["gpid", a] for a in ALGORITHMS) > 5.0
    assert max(loss[c, a] for c in ("pid", "smc", "gsmc") for a in ALGORITHMS) < 3.0


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_noisy_slip_measurement(controller):
    """The paper's noise power 1e-5 (plant: variance power / Tn = 0.01, sigma = 0.1 on the slip):
    every controller still stops the car with a finite torque in [0, 9.03] and no lock before the
    switch (robustness only; with this much noise the SMC laws drift to small slips, see report)."""
    r = simulate(controller, "constant", "jacobi", noise=1e-5)
    assert r["plant.stopped"][-1]
    torque = r["controller.brake_torque"]
    assert np.isfinite(torque).all() and torque.min() >= 0.0 and torque.max() <= 9.03
    assert r["plant.slip"][r["controller.abs_active"]].max() < 0.9


@pytest.mark.parametrize("kwargs, match", [
    ({"algorithm": "newton"}, "^algorithm = 'newton'"),
    ({"controller": "lqr"}, "^controller = 'lqr'"),
    ({"controller_params": {"Ts": 2e-3}}, "^Ts = 0.002"),
    ({"reference": "constant", "reference_params": {"mode": "velocity"}}, "contradicts"),
    ({"step": 0.0}, "^step = 0.0"),
    ({"stop_time": math.nan}, "^stop_time = nan"),
    ({"controller_params": {"Kp": -1}}, "^Kp = -1"),
    ({"plant_params": {"v0": -1.0}}, "^v0 = -1.0"),
])
def test_bad_arguments(kwargs, match):
    """Bad loop arguments and component parameters raise ValueError naming them."""
    args = {"controller": "pid", "stop_time": 0.01}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        run(**args)
