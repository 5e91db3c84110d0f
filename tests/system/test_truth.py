"""The monolithic truth (cosim/truth.py) and how far the co-simulations are from it.

Where the expected numbers come from:
* open loop, constant torque: ``cosim.engines.integration.integrate`` (the plant core by solve_ivp, DOP853,
  rtol 1e-11, restarted every step), an integration written independently of ``cosim.engines.truth``; the
  two tolerances (1e-10 and 1e-11) bound the agreement: 1e-8 relative is asked;
* closed loop: an exact consequence of (2)-(3): r2 (2) + r1 (3) cancels the friction force, so with
  d1 = d2 = 0 and both wheels above 20 rad/s (tanh = 1 to the last bit) Q = r2 J1 w1 + r1 J2 w2
  obeys Q(t_k+1) - Q(t_k) = -h (r2 (M10 + TB_k) + r1 M20) for the torque TB_k held over
  [t_k, t_k+1). It holds only if the recorded torque of row k is the one applied after t_k, which
  is the zero-order-hold convention; the controller's torque of row k is also replayed from y_k;
* Gauss-Seidel against the truth, 1 ms, no noise: MEASURED here (benchmarks/step_convergence.py
  prints all eight systems): slip RMS 4.7e-7 .. 9.6e-7, largest slip difference 2.6e-5 .. 3.8e-5 (at
  the wheel lock after the ABS switches off at 3 m/s, where the plant's RK4 is least accurate),
  stopping distance within 1.5e-7 m; asserted with about 2x margin. Jacobi differs by the one-step
  delay: slip RMS 4.6e-3 .. 1.1e-2 against the truth, but within the Gauss-Seidel bounds of the truth
  run with the same delay (``delay=True``) - except the PID, whose Jacobi loop is unstable below
  ~7 m/s (controllers/pid.py): there a 1e-11 difference grows 1.12x per sample into a different
  phase of the limit cycle, so only the samples above 7 m/s are compared;
* the step sweep (smc-constant, 1/2/5 ms): slip RMS above 10 m/s MEASURED 3.1e-9, 5.4e-8, 2.4e-6
  (Gauss-Seidel, the RK4 plant: order ~4) and 1.12e-3, 2.23e-3, 5.51e-3 (Jacobi: order 1).
"""
import functools

import numpy as np
import pytest

from cosim.engines.core_loop import make_controller
from cosim import registry
from cosim import scenario
from cosim.engines import truth
from cosim.run import simulate
from cosim.ssp import SSP_SOURCES, read_system
from cosim.engines.integration import integrate
from plant.rig import Rig

NO_NOISE = {"noise_power": 0.0}


def case(name):
    controller, reference = registry.SYSTEMS[name]
    sc = scenario.scenario(controller, reference)
    plant = {**sc["plant"], **NO_NOISE}
    ctrl = {k: v for k, v in sc["controller"].items() if k != "Ts"}
    return controller, reference, plant, ctrl, sc["reference"]


@functools.lru_cache(maxsize=None)
def truth_run(name, step=1e-3, delay=False):
    controller, reference, plant, ctrl, ref = case(name)
    return truth.integrate_closed_loop(controller, reference, step, plant, ctrl, ref, delay=delay)


_cosim: dict = {}


def cosim_run(fmus, name, algorithm, step=1e-3):
    key = (name, algorithm, step)
    if key not in _cosim:
        system = read_system(SSP_SOURCES / name, fmu_dir=fmus["AbsRig"].parent)
        result = simulate(system, algorithm, {"plant": NO_NOISE, "controller": {"Ts": step}}, step=step)
        assert result.error is None, result.error
        _cosim[key] = result.data
    return _cosim[key]


# -- the truth on its own ---------------------------------------------------------------------------
def test_open_loop_equals_plant_reference():
    """A constant 3 N.m (the wheel rolls at slip ~0.03) for 0.5 s: the truth's plant trajectory is
    that of cosim.engines.integration.integrate to 1e-8 relative."""
    out = truth.integrate_closed_loop(step=1e-3, stop_time=0.5, torque=lambda t: 3.0)
    ref = integrate(Rig(), [3.0] * 500, 1e-3)
    assert len(out) == 501
    for i, field in enumerate(("plant.omega1", "plant.omega2", "plant.distance")):
        scale = np.abs(ref[:, i]).max()
        assert np.max(np.abs(out[field] - ref[:, i])) <= 1e-8 * scale, field
    assert np.all(out["controller.brake_torque"] == 3.0)
    assert 0.02 < out["plant.slip"][-1] < 0.05


@pytest.mark.parametrize("name", ["gsmc-constant", "pid-velocity"])
def test_closed_loop_momentum_balance_shows_zero_order_hold(name):
    """Q = r2 J1 w1 + r1 J2 w2 falls by exactly h (r2 (M10 + TB_k) + r1 M20) over each step with
    d1 = d2 = 0 (module docstring), TB_k being the torque recorded at row k; and TB_k is the
    controller's answer to the row-k outputs (replayed through a fresh controller)."""
    controller, reference, plant, ctrl, ref = case(name)
    plant = {**plant, "d1": 0.0, "d2": 0.0}
    h = 1e-3
    out = truth.integrate_closed_loop(controller, reference, h, plant, ctrl, ref)
    rig = Rig(plant)
    q = rig.r2 * rig.J1 * out["plant.omega1"] + rig.r1 * rig.J2 * out["plant.omega2"]
    tb = out["controller.brake_torque"]
    fast = (out["plant.omega1"][:-1] > 20.0) & (out["plant.omega1"][1:] > 20.0)
    assert fast.sum() > 1000
    predicted = -h * (rig.r2 * (rig.M10 + tb[:-1]) + rig.r1 * rig.M20)
    error = np.abs(np.diff(q) - predicted)[fast]
    assert error.max() <= 1e-9 * np.abs(q).max()
    # the torque one row late (the Jacobi convention) does not balance
    late = -h * (rig.r2 * (rig.M10 + np.concatenate([[tb[0]], tb[:-2]])) + rig.r1 * rig.M20)
    assert np.abs(np.diff(q) - late)[fast].max() > 1e3 * error.max()
    # replay: TB_k = C(y_k, R(V_k)) with the controller's state advanced by the previous rows
    c = make_controller(controller, {**ctrl, "Ts": h})
    for k in range(len(out) - 1):
        u = c.evaluate(out["plant.slip_measured"][k], out["reference.slip_ref"][k], out["plant.omega1"][k],
                       out["plant.omega2"][k], out["plant.vehicle_speed"][k])
        assert u == tb[k], f"row {k}"
        c.commit()


def test_bad_arguments():
    with pytest.raises(ValueError, match="step"):
        truth.integrate_closed_loop(step=0.0)
    with pytest.raises(ValueError, match="encoder"):
        truth.integrate_closed_loop(plant_params={"encoder": True})


# -- co-simulation against the truth ----------------------------------------------------------------
GS_BOUNDS = {"slip_rms": 2e-6, "slip_max": 8e-5, "distance": 4e-7}


@pytest.mark.parametrize("name", ["pid-constant", "gpid-velocity", "smc-constant", "gsmc-velocity"])
def test_gauss_seidel_equals_truth_up_to_the_plant_integrator(fmus, name):
    d = truth.compare(cosim_run(fmus, name, "gauss-seidel"), truth_run(name))
    assert d.stop_time == 0.0
    assert d.slip_rms <= GS_BOUNDS["slip_rms"], d
    assert d.slip_max <= GS_BOUNDS["slip_max"], d
    assert abs(d.distance) <= GS_BOUNDS["distance"], d
    # while the wheel rolls fast the plant's RK4 and solve_ivp agree to far less
    assert d.slip_rms_fast <= 3e-8, d


def test_gauss_seidel_equals_truth_with_the_seeded_noise(fmus):
    """With the scenario's noise (power 1e-8, seed 0) the truth samples the same sequence at t_k: the
    noise parts of the measured slips agree to rounding and the runs as closely as without noise."""
    controller, reference, plant, ctrl, ref = case("gsmc-constant")
    noisy = {**plant, "noise_power": scenario.PAPER_NOISE["noise_power"]}
    out = truth.integrate_closed_loop(controller, reference, 1e-3, noisy, ctrl, ref)
    system = read_system(SSP_SOURCES / "gsmc-constant", fmu_dir=fmus["AbsRig"].parent)
    gs = simulate(system, "gauss-seidel").data
    d = truth.compare(gs, out)
    assert d.slip_rms <= GS_BOUNDS["slip_rms"] and abs(d.distance) <= GS_BOUNDS["distance"], d
    n = d.samples
    noise_gs = gs["plant.slip_measured"][:n] - gs["plant.slip"][:n]
    noise_truth = out["plant.slip_measured"][:n] - out["plant.slip"][:n]
    assert np.std(noise_gs) > 1e-3 and np.max(np.abs(noise_gs - noise_truth)) <= 1e-15


@pytest.mark.parametrize("name", ["pid-constant", "gpid-velocity", "smc-constant", "gsmc-velocity"])
def test_jacobi_differs_from_truth_by_the_one_step_delay(fmus, name):
    jacobi = cosim_run(fmus, name, "jacobi")
    d = truth.compare(jacobi, truth_run(name))
    assert d.slip_rms >= 4e-3, d            # 4.6e-3 .. 1.1e-2 measured: the delay
    delayed = truth_run(name, delay=True)
    if name.startswith("pid"):
        # the Jacobi PID loop is unstable below ~7 m/s: compare where it is stable (module docstring)
        n = min(len(jacobi), len(delayed))
        stable = delayed["plant.vehicle_speed"][:n] >= 7.0
        diff = np.abs(jacobi["plant.slip"][:n] - delayed["plant.slip"][:n])[stable]
        assert stable.sum() > 800 and diff.max() <= GS_BOUNDS["slip_max"]
        assert np.sqrt(np.mean(diff ** 2)) <= GS_BOUNDS["slip_rms"]
        return
    dd = truth.compare(jacobi, delayed)
    assert dd.stop_time == 0.0
    assert dd.slip_rms <= GS_BOUNDS["slip_rms"], dd
    assert dd.slip_max <= GS_BOUNDS["slip_max"], dd
    assert abs(dd.distance) <= GS_BOUNDS["distance"], dd


def test_difference_shrinks_with_the_step(fmus):
    """smc-constant at h = 1, 2, 5 ms (Ts = h): both differences shrink with h, Jacobi's like h
    (the delay is one step), Gauss-Seidel's like the RK4 plant's error, h^4 (module docstring)."""
    steps = (1e-3, 2e-3, 5e-3)
    fast = {alg: [truth.compare(cosim_run(fmus, "smc-constant", alg, h), truth_run("smc-constant", h)).slip_rms_fast
                  for h in steps] for alg in ("gauss-seidel", "jacobi")}
    for alg, values in fast.items():
        assert values[0] < values[1] < values[2], (alg, values)
    order = {alg: np.polyfit(np.log(steps), np.log(v), 1)[0] for alg, v in fast.items()}
    assert 0.8 <= order["jacobi"] <= 1.2, order
    assert order["gauss-seidel"] >= 3.5, order
    # and at every step Gauss-Seidel is far closer to the truth than Jacobi
    assert all(g < 1e-2 * j for g, j in zip(fast["gauss-seidel"], fast["jacobi"]))
    # the stopping distance: Jacobi longer by ~45 mm per ms of step (measured 45.5, 89.5, 217 mm),
    # Gauss-Seidel within 0.3 mm (measured 1.4e-4, 2.5e-3, 0.098 mm)
    dist = {h: truth.compare(cosim_run(fmus, "smc-constant", "jacobi", h), truth_run("smc-constant", h)).distance
            for h in steps}
    assert all(30e-3 * h / 1e-3 < dist[h] < 60e-3 * h / 1e-3 for h in steps), dist
    assert all(abs(truth.compare(cosim_run(fmus, "smc-constant", "gauss-seidel", h),
                                 truth_run("smc-constant", h)).distance) < 3e-4 for h in steps)
