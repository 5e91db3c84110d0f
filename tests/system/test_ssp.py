"""The SSP systems of ``ssp/``: generated from the FMUs, schema-valid, packed, runnable.

Expected values: the committed files are compared with what ``cosim.ssp.write_all`` generates now
from the freshly built FMUs (so the SSDs cannot drift from the FMUs' variables and units, nor the SSVs
from ``cosim.scenario.scenario``); the schema is the SSP 1.0 XSD that fmpy ships; units are the FMUs'
declared units; the step is the paper's 1 ms sampling period; a braking run from 70 km/h stops the
car (the paper's stopping distances are 10-20 m; 10-40 m is the plausibility band). The mu-jump
systems (cosim.registry.ROAD_SYSTEMS) are checked like the paper's; tests/system/test_road_systems.py
runs them.
"""
import math
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

from cosim import ssp
from cosim import registry, scenario
from cosim.run import simulate

ROOT = Path(__file__).resolve().parents[2]
NAMES = list(registry.SHIPPED)
PAPER = list(registry.SYSTEMS)


def files_of(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_every_shipped_system_is_committed():
    """The paper's eight and the 32 mu-jump systems (4 controllers x 2 transitions x 2 speeds x 2
    reference variants)."""
    assert len(PAPER) == 8 and len(registry.ROAD_SYSTEMS) == 32 and len(NAMES) == 40
    assert sorted(p.name for p in ssp.SSP_SOURCES.iterdir() if p.is_dir()) == sorted(NAMES)


def test_committed_ssp_folder_equals_what_write_all_generates(fmus, tmp_path):
    ssp.write_all(tmp_path, fmu_dir=fmus["AbsRig"].parent)
    generated = files_of(tmp_path)
    committed = files_of(ssp.SSP_SOURCES)
    assert sorted(committed) == sorted(generated)
    stale = [name for name in generated if generated[name] != committed[name]]
    assert not stale, f"ssp/ differs from cosim.ssp.write_all output in {stale}; regenerate with write_all"


@pytest.mark.parametrize("name", NAMES)
def test_every_ssd_and_ssv_validates_against_the_ssp_schema(name):
    folder = ssp.SSP_SOURCES / name
    assert ssp.validate_folder(folder) == []
    # validate_folder follows the ParameterBindings: make sure it saw every SSV of the folder
    bound = {b.get("source") for b in ET.parse(folder / "SystemStructure.ssd").getroot()
             .iter(f"{{{ssp.NS['ssd']}}}ParameterBinding")}
    assert bound == {f"resources/{p.name}" for p in (folder / "resources").glob("*.ssv")}


def test_validate_folder_reports_a_schema_problem(tmp_path):
    """The validation is not vacuous: an element the schema does not allow is reported with its line."""
    folder = tmp_path / "broken"
    folder.mkdir()
    (folder / "resources").mkdir()
    source = ssp.SSP_SOURCES / registry.DEFAULT_SYSTEM
    text = (source / "SystemStructure.ssd").read_text().replace("<ssd:Elements>", "<ssd:Elements><ssd:Bogus />", 1)
    (folder / "SystemStructure.ssd").write_text(text)
    problems = ssp.validate_folder(folder)
    assert len(problems) >= 1 and "Bogus" in problems[0]


def test_connectors_carry_the_fmu_units(fmus):
    from fmpy import read_model_description

    root = ET.parse(ssp.SSP_SOURCES / registry.DEFAULT_SYSTEM / "SystemStructure.ssd").getroot()
    units = {}
    for comp in root.iter(f"{{{ssp.NS['ssd']}}}Component"):
        md = read_model_description(str(fmus[Path(comp.get("source")).stem]))
        declared = {v.name: v.unit for v in md.modelVariables}
        for conn in comp.iter(f"{{{ssp.NS['ssd']}}}Connector"):
            real = conn.find("ssc:Real", ssp.NS)
            unit = real.get("unit") if real is not None else None
            units[f"{comp.get('name')}.{conn.get('name')}"] = unit
            if real is not None:
                assert unit == declared[conn.get("name")], f"{comp.get('name')}.{conn.get('name')}"
    assert units["plant.brake_torque"] == "N.m"
    assert units["controller.brake_torque"] == "N.m"
    assert units["plant.vehicle_speed"] == "m/s" and units["reference.vehicle_speed"] == "m/s"
    assert units["plant.omega1_measured"] == "rad/s" and units["controller.omega1"] == "rad/s"
    # every unit used is defined in the SSD's unit list
    defined = {u.get("name") for u in root.iter(f"{{{ssp.NS['ssc']}}}Unit")}
    assert {u for u in units.values() if u} <= defined


@pytest.mark.parametrize("name", [registry.DEFAULT_SYSTEM, "pid-velocity"])
def test_osp_step_annotation_reads_back_as_1ms(name):
    system = ssp.read_system(ssp.SSP_SOURCES / name)
    assert system.step == 1e-3
    assert (system.start_time, system.stop_time) == (0.0, scenario.STOP_TIME)
    node = ET.parse(ssp.SSP_SOURCES / name / "SystemStructure.ssd").getroot().find(
        "ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", ssp.NS)
    assert float(node.get("baseStepSize")) == 1e-3


def test_read_system_gives_the_scenario_and_the_wiring(fmus):
    """The SSVs read back as cosim.scenario.system's values (the SSV bytes are checked above; this checks
    the reader), every choice as its code (the FMU's Integer), and the connections and components as
    the scenario's. Nothing is left out of an SSV: no value is a String (OMSimulator imports none)."""
    for name in NAMES:
        system = ssp.read_system(ssp.SSP_SOURCES / name)
        spec = scenario.system(name)
        tables = registry.parameter_tables()
        for comp, values in spec.values.items():
            table = tables[spec.components[comp]]
            coded = {k: table[k].code(v) if table[k].kind == "choice" else v for k, v in values.items()}
            assert system.parameters[comp] == coded, (name, comp)
        assert system.name == name              # the SSD's identifier name maps back to the registry name
        assert system.connections == list(spec.connections), name
        assert sorted(system.components) == sorted(spec.components)


@pytest.mark.parametrize("name", PAPER)
def test_each_system_runs_from_its_packed_ssp_and_stops_the_car(packed, fmus, name):
    path = packed[name]
    with zipfile.ZipFile(path) as zf:
        members = set(zf.namelist())
    controller, _ = registry.SYSTEMS[name]
    assert {"SystemStructure.ssd", "resources/AbsRig.fmu", "resources/SlipReference.fmu",
            f"resources/{registry.CONTROLLERS[controller].fmu}.fmu"} <= members
    # the .ssp is self-contained: its FMUs are found inside it, not in build/fmus
    system = ssp.read_system(path, fmu_dir=Path("/nonexistent"))
    try:
        assert all(Path(system._tmp) in p.parents for p in system.components.values())
        result = simulate(system)
    finally:
        system.cleanup()
    assert result.error is None, result.error
    assert result.stopped_by == "plant.stopped"
    end = result.data[-1]
    assert end["plant.stopped"] and not result.data["plant.stopped"][:-1].any()
    distance = float(end["plant.distance"])
    assert math.isfinite(distance) and 10.0 < distance < 40.0, distance
    assert end["plant.vehicle_speed"] < result.data["plant.vehicle_speed"][0]


def test_pack_skips_what_is_up_to_date(packed, fmus):
    path, built = ssp.pack(registry.DEFAULT_SYSTEM, packed[registry.DEFAULT_SYSTEM].parent,
                           fmu_dir=fmus["AbsRig"].parent)
    assert path == packed[registry.DEFAULT_SYSTEM] and not built


# -- what other engines need (cosim/ssp.py docstring, docs/HOSTS.md) ---------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_ssd_names_are_identifiers_and_read_back_as_the_registry_name(name):
    """OMSimulator refuses any model/system/element name that is not [a-zA-Z][a-zA-Z0-9_]*."""
    import re

    root = ET.parse(ssp.SSP_SOURCES / name / "SystemStructure.ssd").getroot()
    names = [root.get("name"), root.find("ssd:System", ssp.NS).get("name")]
    names += [c.get("name") for c in root.iter(f"{{{ssp.NS['ssd']}}}Component")]
    names += [c.get("name") for c in root.iter(f"{{{ssp.NS['ssd']}}}Connector")]
    assert all(re.fullmatch(r"[a-zA-Z][a-zA-Z0-9_]*", n) for n in names), names
    assert names[:2] == [name.replace("-", "_")] * 2
    assert ssp.read_system(ssp.SSP_SOURCES / name).name == name


@pytest.mark.parametrize("name", NAMES)
def test_omsimulator_annotation_is_the_systems_first_and_gives_the_osp_step(name):
    root = ET.parse(ssp.SSP_SOURCES / name / "SystemStructure.ssd").getroot()
    first = root.find("ssd:System/ssd:Annotations/ssc:Annotation", ssp.NS)
    assert first.get("type") == "org.openmodelica"
    master = first.find("oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster", ssp.NS)
    assert master.get("description") == "oms-ma" and float(master.get("stepSize")) == scenario.STEP
    # OMSimulator compares element names with their prefixes literally (pugixml without namespaces)
    text = (ssp.SSP_SOURCES / name / "SystemStructure.ssd").read_text()
    assert "<oms:FixedStepMaster " in text and "<ssc:Annotation type=\"org.openmodelica\">" in text


def test_an_ssd_whose_engine_steps_differ_is_refused(tmp_path):
    import shutil

    folder = tmp_path / "s"
    shutil.copytree(ssp.SSP_SOURCES / registry.DEFAULT_SYSTEM, folder)
    ssd = folder / "SystemStructure.ssd"
    ssd.write_text(ssd.read_text().replace('stepSize="0.001"', 'stepSize="0.002"'))
    with pytest.raises(ssp.SspError, match="OMSimulator step 0.002 s differs from the OSP step 0.001 s"):
        ssp.read_system(folder)


@pytest.mark.parametrize("name", NAMES)
def test_every_ssv_is_the_one_parameter_set(name):
    """ecos applies one named set: all three SSVs of a system carry the same name."""
    for ssv in (ssp.SSP_SOURCES / name / "resources").glob("*.ssv"):
        assert ET.parse(ssv).getroot().get("name") == ssp.PARAMETER_SET == "scenario", ssv


def test_no_ssv_holds_a_string():
    """OMSimulator imports no ssv:String (docs/HOSTS.md): every choice is an ssv:Integer (its code), so
    no value of any shipped system is lost there; the velocity systems' reference.mode is 1."""
    strings, modes = [], {}
    for name in NAMES:
        for ssv in (ssp.SSP_SOURCES / name / "resources").glob("*.ssv"):
            for p in ET.parse(ssv).getroot().iter(f"{{{ssp.NS['ssv']}}}Parameter"):
                if p.find("ssv:String", ssp.NS) is not None:
                    strings.append((name, ssv.stem, p.get("name")))
                if ssv.stem == "reference" and p.get("name") == "mode":
                    modes[name] = p.find("ssv:Integer", ssp.NS).get("value")
    assert strings == []
    assert modes == {name: "0" if name.endswith("-constant") else "1" for name in NAMES}
