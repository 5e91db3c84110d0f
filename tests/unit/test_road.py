"""Roads that change (plant.road, the plant's and the reference's road input, the choice parameters).

Expected values: the road factor along a profile is piecewise linear by definition (docs/MODEL.md,
"Roads that change"), so its values at chosen points are computed by hand; a road factor on the
plant equals the same surface given as the plant's own road parameter bit for bit (the same float
product reaches the same friction formula); the reference's tables equal plant.friction.find_peak
on the scaled LuGre curve.
"""
import math

import pytest

from controllers.parameters import REFERENCE_PARAMETERS
from controllers.reference import Reference, velocity_table
from plant.friction import ROAD_CONDITIONS, FIG3_SPEEDS, IntecoPolynomial, PseudoStaticLuGre, find_peak
from plant.parameters import PARAMETERS_BY_NAME
from plant.rig import MIN_ROAD_FACTOR
from plant.road import (MAX_SEGMENTS, MIN_SCALE, PARAMETERS_BY_NAME as ROAD, Profile, Road, Segment, describe,
                        parse)
from plant.system import RigSystem


# -- choices: an FMI Integer with readable names ------------------------------------------------------
def test_choice_takes_a_name_or_its_code_and_gives_the_name():
    road = PARAMETERS_BY_NAME["road"]
    assert road.kind == "choice"
    assert [road.code(c) for c in road.choices] == [0, 1, 2, 3]
    assert road.check("snow") == road.check(2) == road.check(2.0) == road.check("2") == "snow"
    assert PARAMETERS_BY_NAME["friction_model"].code("lugre") == 1
    assert REFERENCE_PARAMETERS["mode"].code("velocity") == 1


@pytest.mark.parametrize("bad", ["gravel", 4, -1, 1.5, True, None, float("nan"), "", "1e400"])
def test_choice_refuses_anything_else_naming_every_code(bad):
    with pytest.raises(ValueError, match=r"road = .* is not allowed: must be one of 'dry' \(0\), 'wet' \(1\), "
                                         r"'snow' \(2\), 'ice' \(3\)"):
        PARAMETERS_BY_NAME["road"].check(bad)


def test_no_string_parameter_is_left():
    """Every choice of every FMU is a choice (an Integer in the FMU), none a free String."""
    from cosim import registry

    kinds = {(model, p.name): p.kind for model, table in registry.parameter_tables().items() for p in table.values()}
    assert "str" not in kinds.values()
    assert kinds[("AbsRig", "friction_model")] == kinds[("SlipReference", "mode")] == "choice"


# -- the profile --------------------------------------------------------------------------------------
def test_step_profile_changes_at_its_start():
    p = parse("dry:0,ice:12")
    assert [p.factor_at(x) for x in (0.0, 11.999999, 12.0, 50.0)] == [1.0, 1.0, 0.043, 0.043]
    assert [p.index(x) for x in (0.0, 12.0)] == [0, 1]


def test_ramp_is_linear_in_position():
    p = parse("snow:0,dry:8+2")
    snow, dry = ROAD_CONDITIONS["snow"], ROAD_CONDITIONS["dry"]
    assert p.factor_at(8.0) == snow
    assert p.factor_at(9.0) == pytest.approx(snow + 0.5 * (dry - snow), rel=1e-15)
    assert p.factor_at(9.5) == pytest.approx(snow + 0.75 * (dry - snow), rel=1e-15)
    assert p.factor_at(10.0) == dry and p.index(9.0) == 1


def test_scaled_surface_and_three_segments():
    p = parse("dry:0,wet*0.5:3,ice:6+1")
    assert p.factor_at(4.0) == ROAD_CONDITIONS["wet"] * 0.5
    assert p.factor_at(6.5) == pytest.approx((ROAD_CONDITIONS["wet"] * 0.5 + ROAD_CONDITIONS["ice"]) / 2, rel=1e-15)


def test_readable_form_round_trips_through_the_parameters():
    for text in ("dry:0,ice:12", "snow:0,dry:8+2", "dry*0.5:0s,wet:1.5s+0.25s", "wet:0"):
        profile = parse(text)
        again = Profile.from_parameters(profile.parameters())
        assert describe(again) == describe(profile)
        assert again.segments == profile.segments and again.position == profile.position
    assert parse("dry:0,ice:0.5s").position == "time"


@pytest.mark.parametrize("text, message", [
    ("", "no segment"),
    ("dry:3", "first segment 'dry:3' must start at 0"),
    ("mud:0", "surface 'mud' is not allowed: must be one of dry, wet, snow, ice"),
    ("dry:0,ice", "entry 'ice' is not SURFACE"),
    ("dry:0,ice:x", "entry 'ice:x' is not SURFACE"),
    ("dry*0:0", r"scale of 'dry\*0:0' = 0 is out of range: must be a finite number in \[0.001, 1\]"),
    ("dry:0,ice:-2", "start of 'ice:-2' = -2 is out of range"),
    ("dry:0,ice:5+2,snow:6", r"start_3 = 6 is out of range: must be >= 7"),
    ("dry:0,ice:5s,snow:6", "mix metres and seconds"),
    (",".join(["dry:0"] + [f"ice:{k}" for k in range(1, MAX_SEGMENTS + 1)]), "at most 8"),
])
def test_bad_readable_form_is_named(text, message):
    with pytest.raises(ValueError, match=message):
        parse(text)


def test_profile_parameters_are_checked():
    with pytest.raises(ValueError, match="segments = 9 is out of range"):
        Road({"segments": 9})
    with pytest.raises(ValueError, match=r"start_3 = 1 is out of range: must be >= 4"):
        Road({"segments": 3, "start_2": 4.0, "start_3": 1.0})
    with pytest.raises(ValueError, match="surface_2 = 'tar' is not allowed"):
        Road({"surface_2": "tar"})
    with pytest.raises(ValueError, match="the road's position must be finite"):
        Road().evaluate(float("nan"))


def test_road_block_along_distance_and_time():
    road = Road(parse("dry:0,snow:2").parameters())
    assert road.evaluate(1.0, 99.0) == (1.0, 1) and road.evaluate(2.5, 0.0) == (ROAD_CONDITIONS["snow"], 2)
    timed = Road(parse("dry:0,snow:0.25s").parameters())
    assert timed.evaluate(99.0, 0.2) == (1.0, 1) and timed.evaluate(0.0, 0.25) == (ROAD_CONDITIONS["snow"], 2)


def test_smallest_profile_factor_is_one_the_plant_takes():
    assert min(ROAD_CONDITIONS.values()) * MIN_SCALE >= MIN_ROAD_FACTOR
    assert ROAD["scale_1"].low == MIN_SCALE


# -- the plant on a road factor ------------------------------------------------------------------------
def _run(params, factors, torque=4.0, steps=400):
    plant = RigSystem(params)
    rows = []
    for k in range(steps):
        plant.step(torque, 1e-3, k * 1e-3, factors(k))
        rows.append(tuple(plant.outputs().values()))
    return rows


@pytest.mark.parametrize("model", ["lugre", "inteco"])
@pytest.mark.parametrize("road", ["wet", "snow", "ice"])
def test_road_factor_equals_the_plants_own_road(model, road):
    """A dry plant given the road factor of ``road`` is the plant with road = ``road``, bit for bit."""
    theta = ROAD_CONDITIONS[road]
    given = _run({"friction_model": model, "road": "dry"}, lambda k: theta)
    own = _run({"friction_model": model, "road": road}, lambda k: 1.0)
    assert given == own


def test_road_factor_one_is_todays_plant():
    """The default input leaves the plant as it was: same rows as stepping without a road at all."""
    plant = RigSystem()
    rows = []
    for k in range(300):
        plant.step(6.0, 1e-3, k * 1e-3)
        rows.append(tuple(plant.outputs().values()))
    assert rows == _run({}, lambda k: 1.0, torque=6.0, steps=300)


def test_pseudo_static_friction_jumps_with_the_road():
    """No friction state: the step after the change, mu is the new surface's curve at the slip and
    speed of that point (the wheel speeds, the rig's states, are continuous)."""
    plant = RigSystem({"friction_model": "lugre"})
    for k in range(100):
        plant.step(5.0, 1e-3, k * 1e-3, 1.0)
    slip_before = plant.slip
    plant.step(5.0, 1e-3, 0.1, ROAD_CONDITIONS["snow"])
    expected = PseudoStaticLuGre(theta=ROAD_CONDITIONS["snow"]).mu(plant.slip, plant.vehicle_speed)
    assert plant.friction_coefficient == expected
    assert abs(plant.slip - slip_before) < 0.05       # the wheel did not jump


def test_inteco_curve_is_scaled_whole():
    plant = RigSystem()
    for k in range(50):
        plant.step(3.0, 1e-3, k * 1e-3, 0.5)
    assert plant.friction_coefficient == IntecoPolynomial(scale=0.5).mu(plant.slip)
    assert IntecoPolynomial().scaled(1.0) == IntecoPolynomial()


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), 0.0, -0.5, 1.0000001, 1e-6])
def test_bad_road_factor_is_refused_and_changes_nothing(bad):
    plant = RigSystem()
    plant.step(3.0, 1e-3, 0.0, 0.5)
    before = (list(plant.rig.state), plant.outputs(), plant.rig.road_factor)
    with pytest.raises(ValueError, match=r"road_factor = .* is not allowed: must be a finite number in \[1e-05, 1\]"):
        plant.step(3.0, 1e-3, 1e-3, bad)
    assert (list(plant.rig.state), plant.outputs(), plant.rig.road_factor) == before


def test_bad_torque_is_refused_before_the_road_changes():
    plant = RigSystem()
    with pytest.raises(ValueError, match="brake_torque"):
        plant.step(float("nan"), 1e-3, 0.0, 0.5)
    assert plant.rig.road_factor == 1.0


# -- the reference on a road that changes ---------------------------------------------------------------
def test_scaled_tables_are_the_peaks_of_the_scaled_curve():
    theta = ROAD_CONDITIONS["snow"]
    assert velocity_table("dry", theta) == velocity_table("snow")       # one surface, two ways
    mixed = velocity_table("dry", 0.3)
    for peak, speed in zip(mixed, FIG3_SPEEDS):
        exact = find_peak(PseudoStaticLuGre(theta=0.3), speed)
        assert (peak.slip, peak.mu) == (exact.slip, exact.mu)


def test_reference_that_reads_the_road_follows_it():
    ref = Reference({"mode": "velocity"})
    snow = ROAD_CONDITIONS["snow"]
    assert ref.evaluate(15.0, 1.0) == Reference({"mode": "velocity"}).evaluate(15.0)
    ref.commit()
    assert ref.evaluate(15.0, snow) == Reference({"mode": "velocity", "road": "snow"}).evaluate(15.0)


def test_reference_that_keeps_the_initial_road_keeps_it():
    ref = Reference({"mode": "velocity", "follow_road": False})
    snow = ROAD_CONDITIONS["snow"]
    on_snow = Reference({"mode": "velocity", "road": "snow"})
    # before the first sample is committed it reads the input (the t = 0 outputs are those of the road at 0)
    assert ref.evaluate(15.0, snow) == on_snow.evaluate(15.0)
    ref.commit()
    assert ref.evaluate(12.0, 1.0) == on_snow.evaluate(12.0)          # still snow after a change to dry


def test_constant_reference_ignores_the_road_but_checks_it():
    ref = Reference()
    assert ref.evaluate(10.0, 0.043) == Reference().evaluate(10.0)
    with pytest.raises(ValueError, match="road_factor = nan"):
        ref.evaluate(10.0, math.nan)
    with pytest.raises(ValueError, match=r"road_factor = 2.5 is not allowed: must be a finite number in \[1e-05, 2\]"):
        ref.evaluate(10.0, 2.5)


def test_reference_takes_a_host_probing_just_above_the_dry_road():
    """OMSimulator's initialization perturbs the feedthrough input to 1 + 1.5e-8 (its algebraic loop):
    a valid value for the reference, whose table at it is within 1e-7 of the dry road's."""
    probed = Reference({"mode": "velocity"}).evaluate(15.0, 1.0000000149011612)
    dry = Reference({"mode": "velocity"}).evaluate(15.0, 1.0)
    assert probed == pytest.approx(dry, rel=1e-7) and probed != dry


def test_segment_defaults_are_a_dry_road():
    assert Road().outputs() == {"road_factor": 1.0, "segment": 1}
    assert Segment("dry").factor == 1.0

