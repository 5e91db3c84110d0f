"""The plant core: physics sanity of the rig, its integrator against a tight reference, the sensors and
the checks of bad parameters and inputs.

Where the expected numbers come from: equations (2)-(6) of the paper (docs/MODEL.md, "The rig") for the
physics bounds and the quasi-steady rolling slip; cosim.engines.integration.integrate (solve_ivp DOP853,
rtol 1e-11) for the integrator; Simulink's band-limited-white-noise semantics and normal-sampling
statistics for the noise; the encoder definition of the paper (2 pi / 2048 rad; 1 ms quotients, docs/MODEL.md,
"Measurement noise and sensors").
"""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from plant.friction import IntecoPolynomial
from plant.parameters import defaults
from cosim.engines.integration import integrate, open_loop_profile
from plant.rig import Rig
from plant.sensors import BandLimitedNoise, Encoder
from plant.system import OUTPUTS, RigSystem

TS = 1e-3
P = defaults()
FULL = P["brake_torque_max"]


def simulate(params=None, torque=lambda t: 0.0, duration=None, after_stop=0.0, limit=20.0):
    """Outputs of a RigSystem at every 1 ms communication point, as arrays by output name.

    Runs for ``duration`` [s], or (``duration`` None) until ``stopped`` and then ``after_stop`` more
    seconds. Time is k * TS from the integer step count.
    """
    system = RigSystem(params, brake_torque=torque(0.0))
    rows = [system.outputs()]
    k, end = 0, None if duration is None else round(duration / TS)
    while k != end:
        if end is None and system.stopped:
            end = k + round(after_stop / TS)
            continue
        assert k * TS < limit, "the car did not stop"
        system.step(torque(k * TS), TS, time=k * TS)
        k += 1
        rows.append(system.outputs())
    return {name: np.array([r[name] for r in rows], dtype=float) for name in OUTPUTS}


def full(_t):
    return FULL


# -- physics sanity through RigSystem -----------------------------------------------------------------

RUNS = {
    "inteco-full": (None, full),
    "inteco-open-loop": (None, open_loop_profile),
    "lugre-dry-full": ({"friction_model": "lugre"}, full),
}


@pytest.mark.parametrize("case", RUNS)
def test_deceleration_within_what_friction_allows(case):
    """From (3): |dV/dt| = r2 |dw2/dt| <= r2 (r2 mu_max Fn_max + d2 w2_max + M20) / J2, with mu_max,
    Fn_max and w2_max the largest values of the run's own outputs. dV/dt is the mean over each 1 ms
    step, (V_k+1 - V_k) / Ts. Measured: 99.4 % (Inteco), 99.2 % (open loop), 99.6 % (LuGre) of the
    bound; the 0.1 % margin covers peaks of mu Fn between communication points."""
    params, torque = RUNS[case]
    out = simulate(params, torque)
    decel = np.abs(np.diff(out["vehicle_speed"])) / TS
    bound = P["r2"] * (P["r2"] * np.abs(out["friction_coefficient"]).max() * out["normal_force"].max()
                       + P["d2"] * out["omega2"].max() + P["M20"]) / P["J2"]
    assert decel.max() <= 1.001 * bound
    assert decel.max() >= 0.95 * bound      # the bound is the binding limit: the test has teeth


def test_zero_torque_keeps_the_slip_near_zero():
    """Without brake torque the lower wheel's bearing friction (M20 = 0.0925 N.m against M10 =
    0.0032 N.m) drags the upper wheel along, so the wheel runs slightly ahead: slip < 0.

    Quasi-steady estimate from (2), (3), (5) with both wheels rolling together (r1 w1 = r2 w2):
    the common deceleration, the Ft that (2) needs for it, mu = Ft / Fn, and the slip of the Inteco
    curve (7) at that mu. The Inteco curve is very soft near zero (mu ~ w4 slip^2.1 / a), so this slip
    is -1.51e-3, and the brief's expectation |slip| < 1e-3 does not hold; measured max |slip| over
    2 s: 1.508e-3 (at t = 2 s, 0.12 % from the estimate). Asserted: |slip| < 2e-3, slip <= 0, and the
    slip at 2 s within 1 % of the quasi-steady estimate.
    """
    out = simulate(duration=2.0)
    slip = out["slip"]
    assert np.abs(slip).max() < 2e-3
    assert (slip <= 0.0).all()

    w1, w2 = out["omega1"][-1], out["omega2"][-1]
    r1, r2, J1, J2, d1, d2, M10, M20 = (P[k] for k in ("r1", "r2", "J1", "J2", "d1", "d2", "M10", "M20"))
    sgn = math.tanh
    dw2 = (-(r2 / r1) * (d1 * w1 + M10 * sgn(w1)) - d2 * w2 - M20 * sgn(w2)) / (J2 + J1 * (r2 / r1) ** 2)
    ft = (J1 * (r2 / r1) * dw2 + d1 * w1 + M10 * sgn(w1)) / r1
    phi = math.radians(P["phi"])
    load = d1 * w1 + M10 * sgn(w1) + P["Mg"]
    mu = brentq(lambda m: m * load / (P["L"] * (math.sin(phi) - m * math.cos(phi))) - ft, -0.1, 0.1)
    expected = brentq(lambda s: IntecoPolynomial().mu(s) - mu, -0.1, -1e-4)
    assert slip[-1] == pytest.approx(expected, rel=0.01)


def test_full_torque_locks_the_wheel_and_the_car_stops():
    """Full torque from 70 km/h: the slip passes 0.9 within 0.5 s (measured 0.266 s), the car stops
    (measured 2.28 s, 13.5 m), stopped latches, the distance never decreases and every output stays
    finite, also 0.5 s into standstill."""
    out = simulate(torque=full, after_stop=0.5)
    t = np.arange(len(out["slip"])) * TS
    assert out["slip"][t <= 0.5].max() > 0.9
    stopped = out["stopped"].astype(bool)
    first = int(np.argmax(stopped))
    assert stopped[first:].all() and not stopped[:first].any()
    assert out["vehicle_speed"][first] <= P["stop_speed"] < out["vehicle_speed"][first - 1]
    assert 1.0 < t[first] < 4.0
    assert (np.diff(out["distance"]) >= 0.0).all()
    for name, values in out.items():
        assert np.isfinite(values).all(), name


@pytest.mark.parametrize("params", [{"friction_model": "lugre", "road": road} for road in ("dry", "ice")]
                         + [{"brake_lag": True, "encoder": True, "noise_power": 1e-5}, {"v0": 0.0}],
                         ids=["lugre-dry", "lugre-ice", "lag-encoder-noise", "v0-zero"])
def test_other_configurations_stop_with_finite_outputs(params):
    """Full torque through standstill in other configurations: finite outputs, monotonic distance,
    the car stops (measured: LuGre dry 1.40 s, ice 11.3 s, lag 2.31 s; v0 = 0 at once). LuGre dry
    does not lock: r1 mu Fn ~ 24 N.m exceeds the 9.03 N.m brake (max slip 0.19)."""
    out = simulate(params, full, after_stop=0.2)
    assert out["stopped"][-1] == 1.0
    assert (np.diff(out["distance"]) >= 0.0).all()
    for name, values in out.items():
        assert np.isfinite(values).all(), name


# -- the integrator against the tight reference ------------------------------------------------------

@pytest.mark.parametrize("lag", [False, True], ids=["no-lag", "brake-lag"])
def test_integrator_matches_tight_reference(lag):
    """RK4 with adaptive substeps (Rig.advance) against solve_ivp DOP853 at rtol 1e-11 for the open-loop
    profile over 3.2 s (rolling, lock at 1 s, standstill from about 3.0 s).

    Rolling (t <= 1 s): relative error <= 1e-6 in w1, w2, s (measured <= 9.2e-11). Over the whole
    run, absolute: w1, w2 < 1e-3 rad/s (measured with RATE_STEP 0.5: 6.2e-4 and 3.1e-5 without the
    lag, 5.5e-4 and 2.7e-5 with it, at the lock transient, 1.22-1.28 s), s < 1e-6 m (measured 5.5e-8),
    M1 < 1e-6 N.m with the lag (measured 3.6e-9)."""
    n = round(3.2 / TS)
    torques = [open_loop_profile(k * TS) for k in range(n)]
    ref = integrate(Rig({"brake_lag": lag}), torques, TS)
    rig = Rig({"brake_lag": lag})
    got = [[rig.state[i] for i in (0, 1, 2, 5)]]
    for tb in torques:
        rig.advance(tb, TS)
        got.append([rig.state[i] for i in (0, 1, 2, 5)])
    got = np.array(got)
    t = np.arange(n + 1) * TS
    rolling = (t > 0.0) & (t <= 1.0)               # t = 0: s = 0 has no relative error
    err = np.abs(got - ref)
    rel = (err[rolling, :3] / np.abs(ref[rolling, :3])).max(axis=0)
    assert (rel <= 1e-6).all(), rel
    assert err[:, 0].max() < 1e-3 and err[:, 1].max() < 1e-3, err.max(axis=0)
    assert err[:, 2].max() < 1e-6
    assert err[:, 3].max() < 1e-6
    assert ref[-1, 1] * P["r2"] < P["stop_speed"]  # the horizon reaches standstill


# -- sensors ------------------------------------------------------------------------------------------

def noise_samples(noise, n):
    return np.array([noise.sample(j) for j in range(n)])


def test_noise_is_reproducible_and_seeded():
    a = noise_samples(BandLimitedNoise(1e-5, 1e-3, seed=7), 5000)
    b = noise_samples(BandLimitedNoise(1e-5, 1e-3, seed=7), 5000)
    c = noise_samples(BandLimitedNoise(1e-5, 1e-3, seed=8), 5000)
    assert np.array_equal(a, b)                    # bit for bit: same generator, same stream
    assert not np.any(a == c)


def test_noise_variance_is_power_over_sample_time():
    """Simulink semantics: variance = power / Tn = 1e-5 / 1e-3 = 0.01. For N = 20000 Gaussian samples
    the sample variance has relative standard deviation sqrt(2 / N) = 1 %, the mean has standard
    deviation sigma / sqrt(N): both asserted to 5 standard errors."""
    n = 20000
    x = noise_samples(BandLimitedNoise(1e-5, 1e-3, seed=3), n)
    variance = 1e-5 / 1e-3
    assert abs(x.var(ddof=1) / variance - 1.0) <= 5.0 * math.sqrt(2.0 / n)
    assert abs(x.mean()) <= 5.0 * math.sqrt(variance / n)


def test_noise_is_held_for_its_sample_time():
    """Tn = 5 ms queried at 1 ms: 5 equal values per sample, a new value at each multiple of Tn."""
    noise = BandLimitedNoise(1e-5, 5e-3, seed=1)
    values = np.array([noise.at(k * 1e-3) for k in range(100)])
    blocks = values.reshape(20, 5)
    assert (blocks == blocks[:, :1]).all()
    assert (np.diff(blocks[:, 0]) != 0.0).all()
    assert BandLimitedNoise(0.0, 1e-3, seed=1).at(0.5) == 0.0


def test_blocked_generation_equals_one_by_one():
    """The noise draws blocks of 4096 normals; the stream equals numpy's standard_normal drawn one by
    one from PCG64(seed), times sigma = sqrt(power / Tn), across block boundaries."""
    n, seed = 10000, 11
    sigma = math.sqrt(1e-5 / 1e-3)
    rng = np.random.Generator(np.random.PCG64(seed))
    expected = np.array([sigma * rng.standard_normal() for _ in range(n)])
    assert np.array_equal(noise_samples(BandLimitedNoise(1e-5, 1e-3, seed), n), expected)


RES = 2.0 * math.pi / 2048


def test_encoder_quantisation():
    enc = Encoder(RES, TS, 0.0, 0.0)
    for angle in np.linspace(0.0, 50.0, 1001):
        q = enc.quantise(angle)
        steps = q / RES
        assert abs(steps - round(steps)) < 1e-9
        assert -1e-9 <= angle - q < RES


def test_encoder_speeds_are_differential_quotients():
    """Through RigSystem with the encoder on: each measured speed is (q(th_k) - q(th_k-1)) / Ts of the
    rig's own angles, within resolution / Ts (3.07 rad/s) of the true mean speed over the step."""
    system = RigSystem({"encoder": True})
    enc = Encoder(RES, TS, 0.0, 0.0)                # only its quantise()
    assert (system.omega1_measured, system.omega2_measured) == (system.omega1, system.omega2)
    last = system.rig.state[3:5]
    for k in range(800):
        system.step(open_loop_profile(k * TS), TS, time=k * TS)
        th = system.rig.state[3:5]
        for i, measured in enumerate((system.omega1_measured, system.omega2_measured)):
            quotient = (enc.quantise(th[i]) - enc.quantise(last[i])) / TS
            assert measured == pytest.approx(quotient, rel=1e-9, abs=1e-9)
            assert abs(measured - (th[i] - last[i]) / TS) <= RES / TS * (1.0 + 1e-9)
        last = th


# -- bad parameters and inputs ------------------------------------------------------------------------

BAD = [
    ({"J1": -7.53e-3}, "J1", "[1e-05, 100]"),
    ({"J1": 0.0}, "J1", "[1e-05, 100]"),
    ({"r1": -0.0995}, "r1", "[0.01, 1]"),
    ({"r1": 0.0}, "r1", "[0.01, 1]"),
    ({"r1": 5e-324}, "r1", "[0.01, 1]"),              # gave NaN outputs after an accepted start
    ({"Mg": 1e300}, "Mg", "(0, 1000]"),               # "stopped" with w ~ 2e295 rad/s
    ({"v0": float("nan")}, "v0", "[0, 100]"),
    ({"friction_model": "lugre", "phi": 30.0}, "phi", ", 90) deg"),
    ({"phi": 20.0}, "phi", ", 90) deg"),
]


@pytest.mark.parametrize("build", [Rig, RigSystem], ids=["Rig", "RigSystem"])
@pytest.mark.parametrize("params, name, allowed", BAD, ids=[f"{b[1]}={list(b[0].values())[-1]}" for b in BAD])
def test_bad_parameters_name_the_variable_and_range(build, params, name, allowed):
    with pytest.raises(ValueError) as info:
        build(params)
    message = str(info.value)
    assert message.startswith(f"{name} = ") and allowed in message, message


def test_phi_limit_is_the_friction_bound():
    """sin(phi) - mu cos(phi) > 0 needs phi > atan(mu_max): the message's lower limit is that angle,
    and phi just above it is accepted (LuGre: mu bound ~1.39 at 70 km/h, limit ~54 deg)."""
    with pytest.raises(ValueError) as info:
        Rig({"friction_model": "lugre", "phi": 30.0})
    limit = float(str(info.value).split("phi must be in (")[1].split(",")[0])
    bound = Rig({"friction_model": "lugre"}).mu_bound
    assert limit == pytest.approx(math.degrees(math.atan(bound)), abs=0.01)
    Rig({"friction_model": "lugre", "phi": limit + 0.01})


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_brake_torque_is_refused(bad):
    with pytest.raises(ValueError, match=r"brake_torque = .* must be a finite number .*\[0, 9.03\] N.m"):
        RigSystem(brake_torque=bad)
    system = RigSystem()
    state = list(system.rig.state)
    with pytest.raises(ValueError, match="brake_torque"):
        system.step(bad, TS)
    assert system.rig.state == state              # nothing was integrated


def test_out_of_range_brake_torque_is_clamped():
    """Rig.clamp: a negative command brakes with 0, one above brake_torque_max with the maximum."""
    rig = Rig()
    assert rig.clamp(-3.0) == 0.0 and rig.clamp(1e6) == FULL and rig.clamp(2.5) == 2.5
    for bad, good in ((-3.0, 0.0), (50.0, FULL)):
        a, b = RigSystem(brake_torque=bad), RigSystem(brake_torque=good)
        for _ in range(50):
            a.step(bad, TS)
            b.step(good, TS)
        assert a.outputs() == b.outputs()
        assert a.brake_torque_applied == good


# -- the brake actuator lag -----------------------------------------------------------------------------

def test_brake_lag_step_response_is_rk4_of_the_first_order_lag():
    """dM1/dt = c31 (TB - M1) is linear and decoupled from the wheels: one RK4 substep of length h maps
    M1 - TB to (M1 - TB) R(-c31 h), R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24. After each step the applied
    torque must be TB (1 - prod R(-c31 h_i)^n_i) with the step's own substep count n_i (Rig.last_substeps),
    i.e. 1 - exp(-t / tau) discretised exactly as implemented; and within RK4's error of 1 - exp(-c31 t)."""
    rig = Rig({"brake_lag": True})
    tb, c31 = 4.0, rig.c31
    assert rig.params["brake_lag"] and c31 == 20.37        # the manual's bandwidth, tau = 49 ms
    remaining = 1.0
    for k in range(1, 301):
        rig.advance(tb, TS)
        n = rig.last_substeps
        z = -c31 * TS / n
        remaining *= (1.0 + z + z * z / 2.0 + z ** 3 / 6.0 + z ** 4 / 24.0) ** n
        assert rig.applied_torque == pytest.approx(tb * (1.0 - remaining), rel=1e-12, abs=1e-13)
        # against the continuous response: R(-z) - e^-z < z^5/120 (the alternating Taylor tail), so with
        # z = c31 Ts (one substep; more substeps only shrink it) |R^k - e^(-kz)| <= e^(-kz) expm1(k d),
        # d = e^z z^5 / 120 (about 3e-11: at most 2.2e-9 N.m at k = 49)
        z = c31 * TS
        bound = tb * math.exp(-k * z) * math.expm1(k * math.exp(z) * z ** 5 / 120.0)
        assert abs(rig.applied_torque - tb * (1.0 - math.exp(-c31 * k * TS))) <= bound


def test_without_lag_the_command_acts_at_once():
    rig = Rig()
    rig.advance(4.0, TS)
    assert rig.applied_torque == 4.0 and rig.state[5] == 0.0
