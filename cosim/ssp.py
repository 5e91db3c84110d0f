"""SSP 1.0 systems: generate the SSDs and SSVs of ``ssp/``, read them, pack self-contained ``.ssp``.

Layout of one system in the repository (an unpacked SSP)::

    ssp/<name>/SystemStructure.ssd
    ssp/<name>/resources/<component>.ssv      parameter set of each component (the paper's scenario)

The SSD references each FMU as ``resources/<Model>.fmu``. ``abs-cosim build`` packs the folder and the
built FMUs into ``build/ssp/<name>.ssp``; reading an SSD from the repository folder, where no FMU is
stored, falls back to ``build/fmus/<Model>.fmu`` (an ``.ssp`` archive only to a folder the user names,
``run --fmus DIR``). Whatever the SSD says, nothing outside the archive or the folder is read: one
confinement rule (:func:`member`) for every FMU and SSV reference. Connectors carry the units of the
FMU variables.

What other engines need, side by side (docs/HOSTS.md has the measurements):

* **Names.** The SSD's model and system names are identifiers (:func:`ssd_name`: ``gsmc-constant`` ->
  ``gsmc_constant``; OMSimulator refuses any other name: ``"gsmc-constant" is not a valid ident``). The
  folder, the ``.ssp`` file and the CLI keep the registry name; :func:`read_system` maps an SSD name
  back to its registry name.
* **Step.** The communication step (1 ms) is written twice: in the default experiment as the OSP
  annotation (libcosim; ecos takes the step from its API) and in the system as OMSimulator's
  ``org.openmodelica`` annotation (a fixed-step "oms-ma" master; without it OMSimulator picks a system
  type it then cannot run). The reader takes the OSP one and refuses an SSD where they differ.
* **Parameter sets.** Every SSV carries the same name, :data:`PARAMETER_SET`. ecos groups SSV values by
  that name and applies one named set (``init(parameter_set="scenario")``); with the three different
  names of earlier versions no single name covered all components. ecos 0.7.2 applies *no* set on a
  plain ``init()`` (its ``simulation::init`` applies one only when a name is given), so the name must
  be passed; the FMUs' start values are the defaults, not the scenario (noise, reference mode).
* **No String parameters.** OMSimulator imports Real, Integer and Boolean SSV values and logs "Unknown
  ParameterBinding-type" for any other (``Values::importStartValuesHelper``); libcosim ignores FMI
  Enumeration variables and fails on ``ssv:Enumeration``, ecos refuses it. So every choice of our FMUs
  (``friction_model``, ``road``, ``mode``, a road profile's surfaces) is an FMI Integer, written as
  ``ssv:Integer`` with its code (:meth:`plant.parameters.Parameter.code`: ``mode`` 0 constant,
  1 velocity); the SSVs hold no String. A String value equal to the FMU's start value (a foreign
  FMU's) is still left out, since every host starts from that value anyway.
* **Mu-jump systems** (:data:`cosim.registry.ROAD_SYSTEMS`) have a fourth component, ``road``
  (:mod:`cosim.scenario`); everything above holds for them unchanged.
"""
from __future__ import annotations

import hashlib
import math
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from . import archives, registry, scenario, stamps
from .files import replacing
from .master import Connection
from .paths import FMU_DIR, SSP_SOURCES

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)

OSP_ANNOTATION = "com.opensimulationplatform"
#: OMSimulator's vendor annotation (its ``oms::ssp::Draft20180219::annotation_type``). OMSimulator reads
#: only the *first* annotation of a system, so it is the system's only one.
OMS_ANNOTATION = "org.openmodelica"
#: The one parameter-set name of every SSV (what ``ecos`` is told to apply; see the module docstring).
PARAMETER_SET = "scenario"


def ssd_name(system: str) -> str:
    """The identifier form of a system name used inside the SSD (``gsmc-constant`` -> ``gsmc_constant``)."""
    ident = system.replace("-", "_")
    if not ident.isidentifier():
        raise SspError(f"system name {system!r} is not allowed: with '-' read as '_' it must be an "
                       f"identifier (letters, digits, '_', '-'; not starting with a digit)")
    return ident


def _system_name(ident: str) -> str:
    """Registry name of an SSD name (inverse of :func:`ssd_name` for the registry's systems)."""
    for name in registry.SHIPPED:
        if ident == ssd_name(name):
            return name
    return ident


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _required(element: ET.Element, attribute: str, where: Path | str) -> str:
    """The attribute ``attribute`` of ``element``, or SspError naming the element and the file."""
    value = element.get(attribute)
    if value is None:
        tag = element.tag.rsplit("}", 1)[-1]
        raise SspError(f"{where}: a {tag} element has no {attribute} attribute")
    return value


def _number(value: float) -> str:
    return repr(float(value))


class SspError(ValueError):
    """An SSD or SSV that cannot be used: schema problem, missing file, bad value."""


# -- writing ------------------------------------------------------------------------------------
def _connectors(parent: ET.Element, md) -> set[str]:
    units = set()
    node = ET.SubElement(parent, _q("ssd", "Connectors"))
    for v in md.modelVariables:
        if v.causality not in ("input", "output"):
            continue
        c = ET.SubElement(node, _q("ssd", "Connector"), name=v.name, kind=v.causality)
        if v.type == "Real":
            attrib = {"unit": v.unit} if v.unit else {}
            units.update([v.unit] if v.unit else [])
            ET.SubElement(c, _q("ssc", "Real"), attrib)
        else:
            ET.SubElement(c, _q("ssc", v.type))
    return units


def _ssv(name: str, values: dict[str, Any], md) -> ET.Element:
    root = ET.Element(_q("ssv", "ParameterSet"), version="1.0", name=name)
    params = ET.SubElement(root, _q("ssv", "Parameters"))
    variables = {v.name: v for v in md.modelVariables}
    table = registry.parameter_tables().get(md.coSimulation.modelIdentifier, {})
    for var, value in values.items():
        v = variables[var]
        if v.type == "String" and value == v.start:
            continue        # OMSimulator cannot import ssv:String; the FMU starts from this value
        if v.type == "Integer" and var in table and table[var].kind == "choice":
            value = table[var].code(value)       # a choice by name -> its Integer (plant.parameters)
        p = ET.SubElement(params, _q("ssv", "Parameter"), name=var)
        if v.type == "Real":
            attrib = {"value": _number(value)}
            if v.unit:
                attrib["unit"] = v.unit
            ET.SubElement(p, _q("ssv", "Real"), attrib)
        elif v.type == "Boolean":
            ET.SubElement(p, _q("ssv", "Boolean"), value="true" if value else "false")
        else:
            ET.SubElement(p, _q("ssv", v.type), value=str(value))
    return root


def _write_xml(root: ET.Element, path: Path) -> None:
    ET.indent(root, space="  ")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n")


def write_system(name: str, folder: Path, fmu_dir: Path = FMU_DIR) -> Path:
    """Write ``folder/SystemStructure.ssd`` and its SSVs for the system ``name``; returns the SSD."""
    from fmpy import read_model_description

    from plant.units import UNITS

    spec = scenario.system(name)
    models, values = spec.components, spec.values
    ident = ssd_name(name)
    root = ET.Element(_q("ssd", "SystemStructureDescription"), version="1.0", name=ident)
    system = ET.SubElement(root, _q("ssd", "System"), name=ident, description=spec.description)
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    used_units: set[str] = set()
    for component, model in models.items():
        md = read_model_description(str(Path(fmu_dir) / f"{model}.fmu"))
        node = ET.SubElement(elements, _q("ssd", "Component"), name=component,
                             type="application/x-fmu-sharedlibrary", source=f"resources/{model}.fmu")
        used_units |= _connectors(node, md)
        bindings = ET.SubElement(node, _q("ssd", "ParameterBindings"))
        ET.SubElement(bindings, _q("ssd", "ParameterBinding"), source=f"resources/{component}.ssv")
        _write_xml(_ssv(PARAMETER_SET, values[component], md), folder / "resources" / f"{component}.ssv")
    conns = ET.SubElement(system, _q("ssd", "Connections"))
    for c in spec.connections:
        ET.SubElement(conns, _q("ssd", "Connection"), startElement=c.source, startConnector=c.output,
                      endElement=c.target, endConnector=c.input)
    oms = ET.SubElement(ET.SubElement(system, _q("ssd", "Annotations")), _q("ssc", "Annotation"), type=OMS_ANNOTATION)
    info = ET.SubElement(ET.SubElement(oms, _q("oms", "Annotations")), _q("oms", "SimulationInformation"))
    ET.SubElement(info, _q("oms", "FixedStepMaster"), description="oms-ma", stepSize=_number(scenario.STEP),
                  relativeTolerance="0.0001")
    units = ET.SubElement(root, _q("ssd", "Units"))
    for unit in sorted(used_units):
        u = ET.SubElement(units, _q("ssc", "Unit"), name=unit)
        base = {k: (_number(x) if k == "factor" else str(int(x))) for k, x in UNITS[unit].items()}
        ET.SubElement(u, _q("ssc", "BaseUnit"), base)
    experiment = ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime="0.0",
                               stopTime=_number(scenario.STOP_TIME))
    annotations = ET.SubElement(experiment, _q("ssd", "Annotations"))
    annotation = ET.SubElement(annotations, _q("ssc", "Annotation"), type=OSP_ANNOTATION)
    algorithm = ET.SubElement(annotation, _q("osp", "Algorithm"))
    ET.SubElement(algorithm, _q("osp", "FixedStepAlgorithm"), baseStepSize=_number(scenario.STEP))
    ssd = folder / "SystemStructure.ssd"
    _write_xml(root, ssd)
    return ssd


def write_all(out: Path = SSP_SOURCES, fmu_dir: Path = FMU_DIR) -> list[Path]:
    """(Re)generate every shipped system (:data:`cosim.registry.SHIPPED`) under ``out``."""
    return [write_system(name, Path(out) / name, fmu_dir) for name in registry.SHIPPED]


# -- validation ---------------------------------------------------------------------------------
def schema_problems(path: Path, schema: str) -> list[str]:
    """Problems of the XML file ``path`` against the SSP 1.0 schema ``schema`` (as fmpy ships it)."""
    from lxml import etree

    import fmpy.ssp

    schema_file = Path(fmpy.ssp.__file__).parent / "schema" / schema
    try:
        tree = etree.parse(str(path))
    except (OSError, etree.XMLSyntaxError) as error:
        return [f"{path}: {error}"]
    validator = etree.XMLSchema(file=str(schema_file))
    if validator.validate(tree):
        return []
    return [f"{path}:{e.line}: {e.message}" for e in validator.error_log]


def validate_folder(folder: Path, label: str | Path | None = None) -> list[str]:
    """Schema problems of an unpacked SSP: its SSD and every SSV it references (inside the system,
    :func:`member`; ``label`` names the system as the user knows it)."""
    folder = Path(folder)
    ssd = folder / "SystemStructure.ssd"
    problems = schema_problems(ssd, "SystemStructureDescription.xsd")
    if problems:
        return problems
    root = ET.parse(ssd).getroot()
    for b in root.iter(_q("ssd", "ParameterBinding")):
        if b.get("source"):
            try:          # the confinement rule first: a file outside the system is never opened
                ssv = member(folder, b.get("source"), "parameter set", label)
            except SspError as error:
                problems.append(str(error))
                continue
            problems += schema_problems(ssv, "SystemStructureParameterValues.xsd")
    return problems


# -- reading ------------------------------------------------------------------------------------
@dataclass
class SystemDescription:
    """A system read from an SSD: what :class:`cosim.master.Master` needs to run it."""

    name: str
    components: dict[str, Path]              # instance name -> FMU path
    connections: list[Connection]
    parameters: dict[str, dict[str, Any]]    # instance name -> {variable: value}
    step: float
    start_time: float = 0.0
    stop_time: float = scenario.STOP_TIME
    folder: Path | None = None
    _tmp: str | None = field(default=None, repr=False)
    archive: Path | None = None              # the .ssp it was unpacked from
    #: instance name -> {variable: where its value is set}: the SSV's path in the system
    #: (``resources/plant.ssv``) or ``SystemStructure.ssd`` for a value bound in the SSD itself
    parameter_sources: dict[str, dict[str, str]] = field(default_factory=dict)

    def describe(self, path: Path) -> str:
        """``path`` as a user knows it: ``system.ssp:resources/AbsRig.fmu`` for a file unpacked from
        the archive (the temporary folder means nothing to them), else the path itself."""
        if self.archive is not None and self._tmp:
            try:
                return f"{self.archive}:{Path(path).relative_to(self._tmp).as_posix()}"
            except ValueError:
                pass
        return str(path)

    def __enter__(self) -> "SystemDescription":
        return self

    def __exit__(self, *exc) -> None:
        self.cleanup()

    def cleanup(self) -> None:
        """Remove the folder an ``.ssp`` archive was unpacked into (``with read_system(...)`` does it)."""
        if self._tmp:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None


def _parameter_value(p: ET.Element, where: str) -> Any:
    for kind in ("Real", "Integer", "Boolean", "String"):
        node = p.find(f"ssv:{kind}", NS)
        if node is None:
            continue
        text = _required(node, "value", where)
        try:
            if kind == "Real":
                return float(text)
            if kind == "Integer":
                return int(text)
            if kind == "Boolean":
                if text not in ("true", "false", "1", "0"):
                    raise ValueError
                return text in ("true", "1")
            return text
        except (TypeError, ValueError):
            raise SspError(f"{where}: parameter {p.get('name')!r} has value {text!r}, not a {kind}") from None
    raise SspError(f"{where}: parameter {p.get('name')!r} has no supported value type")


def _float(text: str | None, where: Path | str, attribute: str) -> float:
    try:
        return float(text if text is not None else "")
    except ValueError:
        raise SspError(f"{where}: {attribute} = {text!r} is not a number of seconds") from None


def read_ssv(path: Path) -> dict[str, Any]:
    problems = schema_problems(path, "SystemStructureParameterValues.xsd")
    if problems:
        raise SspError("invalid SSV: " + "; ".join(problems[:3]))
    root = ET.parse(path).getroot()
    return {_required(p, "name", path): _parameter_value(p, str(path)) for p in root.iter(_q("ssv", "Parameter"))}


def read_system(path: str | Path, fmu_dir: Path | None = None) -> SystemDescription:
    """Read an ``.ssp`` archive, an unpacked SSP folder or its ``SystemStructure.ssd``.

    Validates the SSD and SSVs against the SSP 1.0 schema. Every file the SSD names (FMUs, SSVs) must
    lie inside the system (:func:`member`: no absolute path, no ``../``). A component whose FMU is not
    there is taken by its file name from ``fmu_dir`` when given (the folder the user names); a folder
    or an SSD (never an archive) also falls back to ``build/fmus``. An archive is unpacked by
    :func:`extract_archive` (size limits).
    """
    path = Path(path)
    tmp = None
    if not path.exists():
        raise SspError(f"system file not found: {path}")
    archive = path.is_file() and path.suffix == ".ssp"
    if archive:
        tmp = extract_archive(path)
        try:
            return _read_system(path, Path(tmp), fmu_dir, tmp, archive)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)     # an error never leaves the unpacked archive behind
            raise
    return _read_system(path, path if path.is_dir() else path.parent, fmu_dir, None, archive)


def extract_archive(path: Path) -> str:
    """Unpack the ``.ssp`` ``path`` into a new temporary folder (returned; the caller removes it), within
    :data:`cosim.archives.SSP_LIMITS` (members, sizes, compression ratio, member names: refused with
    :class:`SspError` naming the archive and the member; nothing is left behind)."""
    tmp = tempfile.mkdtemp(prefix="abs-cosim-ssp-")
    try:
        archives.extract(path, tmp, archives.SSP_LIMITS)
    except archives.ArchiveError as error:
        shutil.rmtree(tmp, ignore_errors=True)
        raise SspError(str(error)) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return tmp


def member(root: Path, reference: str | None, where: str, label: str | Path | None = None) -> Path:
    """The file an SSD's ``source`` attribute ``reference`` names, relative to the system's ``root``
    folder (the unpacked archive, or the SSP folder the user named; ``label`` is how the user knows it,
    e.g. the ``.ssp``): the one confinement rule of this reader. An absolute reference, a URI, or one
    that climbs out of ``root`` (``../``, a symbolic link) is refused with :class:`SspError` naming
    ``where`` (the component or parameter set): a system's FMUs and SSVs come from inside it, never
    from elsewhere on the machine."""
    inside = label or root
    if not reference:
        raise SspError(f"{where}: no source given")
    if "://" in reference or reference.startswith("file:"):
        raise SspError(f"{where}: source {reference!r} is a URI: refused, only files inside {inside} are read")
    why = archives.member_problem(reference)
    if why:
        raise SspError(f"{where}: source {reference!r} {why}: refused, only files inside {inside} are read")
    path = root / reference
    if path.exists() and not archives.is_inside(path, root):
        raise SspError(f"{where}: source {reference!r} leads outside {inside} through a symbolic link: refused")
    return path


def _read_system(path: Path, folder: Path, fmu_dir: Path | None, tmp: str | None, archive: bool
                 ) -> SystemDescription:
    """:func:`read_system` once ``folder`` (the unpacked archive, the SSP folder or the SSD's) is known."""
    ssd = path if path.is_file() and path.suffix == ".ssd" else folder / "SystemStructure.ssd"
    if not ssd.exists():
        raise SspError(f"no SystemStructure.ssd in {path}")
    problems = schema_problems(ssd, "SystemStructureDescription.xsd")
    if problems:
        raise SspError("invalid SSD: " + "; ".join(problems[:3]))
    root = ET.parse(ssd).getroot()
    system = root.find("ssd:System", NS)
    if system is None:
        raise SspError(f"{ssd}: no System element")
    components: dict[str, Path] = {}
    parameters: dict[str, dict[str, Any]] = {}
    sources: dict[str, dict[str, str]] = {}
    for c in system.findall("ssd:Elements/ssd:Component", NS):
        name, source = _required(c, "name", ssd), _required(c, "source", ssd)
        if name in components:
            raise SspError(f"{path}: component name {name!r} is used twice; component names must be unique")
        components[name] = _component_fmu(path, folder, name, source, fmu_dir, archive)
        values: dict[str, Any] = {}
        where: dict[str, str] = {}
        for b in c.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            if b.get("source"):
                ssv = member(folder, b.get("source"), f"component {name!r}: parameter set", path)
                if not ssv.exists():
                    raise SspError(f"component {name!r}: parameter set {b.get('source')} not found")
                read = read_ssv(ssv)
                values.update(read)
                where.update(dict.fromkeys(read, str(b.get("source"))))
            for p in b.iter(_q("ssv", "Parameter")):
                values[_required(p, "name", ssd)] = _parameter_value(p, str(ssd))
                where[_required(p, "name", ssd)] = ssd.name
        parameters[name] = values
        sources[name] = where
    connections = []
    for c in system.findall("ssd:Connections/ssd:Connection", NS):
        start, end = c.get("startElement"), c.get("endElement")
        if start is None or end is None:
            raise SspError(f"connection {c.get('startConnector')} -> {c.get('endConnector')}: connections to "
                           f"the system's own connectors are not supported (flat systems only)")
        connections.append(Connection(start, _required(c, "startConnector", ssd), end,
                                      _required(c, "endConnector", ssd)))
    start_time, stop_time, step = _times(root, ssd)
    return SystemDescription(_system_name(_required(root, "name", ssd)), components, connections, parameters, step, start_time,
                             stop_time, folder, tmp, path if archive else None, sources)


def _times(root: ET.Element, ssd: Path | str) -> tuple[float, float, float]:
    """(start time, stop time, communication step) of an SSD's root element (module docstring: the
    OSP step, which OMSimulator's must equal)."""
    system = root.find("ssd:System", NS)
    step = scenario.STEP
    experiment = root.find("ssd:DefaultExperiment", NS)
    start_time, stop_time = 0.0, scenario.STOP_TIME
    if experiment is not None:
        start_time = _float(experiment.get("startTime", "0.0"), ssd, "startTime")
        stop_time = _float(experiment.get("stopTime", repr(scenario.STOP_TIME)), ssd, "stopTime")
        node = experiment.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
        if node is not None:
            step = _float(node.get("baseStepSize"), ssd, "baseStepSize")
    oms = None if system is None else system.find(
        "ssd:Annotations/ssc:Annotation/oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster", NS)
    if oms is not None and oms.get("stepSize") is not None:
        oms_step = _float(oms.get("stepSize"), ssd, "stepSize")
        if oms_step != step:
            raise SspError(f"{ssd}: the OMSimulator step {oms_step!r} s differs from the OSP step {step!r} s: "
                           f"every engine must run the same communication step")
    if not (math.isfinite(step) and step > 0):
        raise SspError(f"{ssd}: step = {step!r} is not allowed: the communication step must be > 0 s")
    return start_time, stop_time, step


def experiment(path: str | Path) -> tuple[float, float, float]:
    """(start, stop, step) of the system at ``path`` (an .ssp, an SSP folder or its SSD), read from the
    SSD alone: nothing is unpacked and no FMU is needed (the command line checks --stop-time with it
    before any work)."""
    path = Path(path)
    try:
        if path.is_file() and path.suffix == ".ssp":
            text = archives.read_member(path, "SystemStructure.ssd", archives.SSP_LIMITS)
            return _times(ET.fromstring(text), f"{path}:SystemStructure.ssd")
        ssd = path if path.suffix == ".ssd" else path / "SystemStructure.ssd"
        return _times(ET.parse(ssd).getroot(), ssd)
    except (OSError, ET.ParseError, archives.ArchiveError) as error:
        raise SspError(f"{path}: cannot read its SystemStructure.ssd ({error})") from None


def _component_fmu(path: Path, folder: Path, name: str, source: str | None, fmu_dir: Path | None,
                   archive: bool) -> Path:
    """The FMU of component ``name``: the system's own file (:func:`member`), else, by its file name,
    from ``fmu_dir`` - for an archive only when the caller names that folder (``--fmus``), for an SSP
    folder or SSD also the default ``build/fmus`` (the repository's templates hold no FMUs)."""
    where = f"component {name!r}"
    own = member(folder, source, where, path)
    if own.is_file():
        return own
    fallback = Path(fmu_dir) if fmu_dir is not None else (None if archive else FMU_DIR)
    if fallback is not None and (fallback / Path(str(source)).name).is_file():
        return fallback / Path(str(source)).name
    if archive:
        extra = f" nor in {fallback}" if fallback is not None else " (name a folder of FMUs with --fmus)"
        raise SspError(f"{where}: FMU {source} is not in the archive {path}{extra}")
    looked = ", ".join(str(p) for p in (own.parent, fallback) if p is not None)
    raise SspError(f"{where}: FMU {source} not found (looked in {looked}); run 'abs-cosim build'")


# -- packing ------------------------------------------------------------------------------------
def pack(name: str, out_dir: Path, fmu_dir: Path = FMU_DIR, source: Path = SSP_SOURCES) -> tuple[Path, bool]:
    """Pack ``source/name`` and its FMUs into ``out_dir/name.ssp``; (path, built) with built False if
    it was up to date: the same SHA-256 of every packed file, and the ``.ssp`` unchanged since it was
    packed (:mod:`cosim.stamps`: a damaged archive is packed again)."""
    folder = Path(source) / name
    ssd = folder / "SystemStructure.ssd"
    if not ssd.exists():
        raise SspError(f"system {name!r} has no {ssd}")
    root = ET.parse(ssd).getroot()
    files = {p.relative_to(folder).as_posix(): p for p in sorted(folder.rglob("*")) if p.is_file()}
    for c in root.iter(_q("ssd", "Component")):
        src = _required(c, "source", ssd)
        fmu = Path(fmu_dir) / Path(src).name
        if not fmu.exists():
            raise SspError(f"system {name!r}: {fmu} is missing; build the FMUs first")
        files[src] = fmu
    digest = hashlib.sha256()
    for arc, p in sorted(files.items()):
        digest.update(arc.encode() + b"\0" + hashlib.sha256(p.read_bytes()).digest())
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{name}.ssp"
    if stamps.up_to_date(target, digest.hexdigest()):
        return target, False
    # a temporary file of its own (two builds at once never write one file), removed on every exit
    with replacing(target, suffix=".partial") as partial:
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
            for arc, p in sorted(files.items()):
                zf.write(p, arc)
    stamps.write(target, digest.hexdigest())
    return target, True
