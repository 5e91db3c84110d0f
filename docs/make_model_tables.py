"""The generated tables of docs/MODEL.md, from the code's own tables, so that the document cannot drift.

    python docs/make_model_tables.py           # rewrite the generated blocks of docs/MODEL.md in place
    python docs/make_model_tables.py --check   # exit 1 (and name the blocks) if any block is stale

Each generated block of docs/MODEL.md sits between the lines ``<!-- BEGIN generated: NAME -->`` and
``<!-- END generated: NAME -->``; everything else in the file is hand-written and left alone. The
blocks (:func:`tables`) are rendered from

* ``rig``: :data:`plant.parameters.RIG_PARAMETERS`,
* ``controllers``: :data:`controllers.parameters.CONTROLLER_PARAMETERS` (the union of the four
  tables, with the controllers that have each parameter),
* ``reference``: :data:`controllers.parameters.REFERENCE_PARAMETERS`,
* ``inteco``: the coefficients of :class:`plant.friction.IntecoPolynomial`,
* ``roads``: :data:`plant.friction.ROAD_CONDITIONS` (with each road's code),
* ``profile``: :data:`plant.road.ROAD_PARAMETERS` (the road profile FMU),
* ``peaks``: the velocity-dependent reference table (:func:`controllers.reference.velocity_table`)
  for every road condition, rounded to 4 decimals.

``tests/unit/test_model_tables.py`` checks that the committed docs/MODEL.md equals what this script
produces now.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from controllers.parameters import CONTROLLER_PARAMETERS, REFERENCE_PARAMETERS  # noqa: E402
from controllers.reference import velocity_table  # noqa: E402
from plant.friction import ROAD_CONDITIONS, IntecoPolynomial  # noqa: E402
from plant.parameters import RIG_PARAMETERS, Parameter  # noqa: E402
from plant.road import MAX_SEGMENTS, ROAD_PARAMETERS  # noqa: E402
from plant.road import PARAMETERS_BY_NAME as PROFILE_PARAMETERS  # noqa: E402

MODEL_MD = ROOT / "docs" / "MODEL.md"
_BLOCK = re.compile(r"(<!-- BEGIN generated: (?P<name>[a-z]+) -->\n)(?P<body>.*?)(<!-- END generated: (?P=name) -->)",
                    re.S)

__all__ = ["tables", "render", "stale", "main"]


def _number(x: float | int) -> str:
    """Shortest exact decimal of ``x`` (integers without a fraction)."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    if x == int(x) and abs(x) < 1e15:
        return str(int(x))
    return repr(float(x))


def _value(p: Parameter) -> str:
    if p.kind == "str":
        return f'"{p.value}"'
    if p.kind == "choice":
        return f'"{p.value}" ({p.code(p.value)})'
    return _number(p.value)


def _unit(p: Parameter) -> str:
    return p.unit if p.unit else "-"


def _range(p: Parameter) -> str:
    """The allowed values, exactly (the same rule as :meth:`Parameter.check`, unrounded)."""
    if p.kind == "str":
        return ", ".join(f'"{c}"' for c in p.choices)
    if p.kind == "choice":
        return ", ".join(f'"{c}" ({i})' for i, c in enumerate(p.choices))
    if p.kind == "bool":
        return "true, false"
    lo = "-inf" if p.low is None else _number(p.low)
    hi = "inf" if p.high is None else _number(p.high)
    left = "[" if p.low is not None and p.low_inclusive else "("
    right = "]" if p.high is not None and p.high_inclusive else ")"
    return ("integer in " if p.kind == "int" else "") + f"{left}{lo}, {hi}{right}"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _parameter_rows(params, extra=None) -> list[list[str]]:
    rows = []
    for p in params:
        row = [f"`{p.name}`", _value(p), _unit(p), _range(p)]
        if extra is not None:
            row.append(extra(p))
        rows += [row + [p.description, p.source]]
    return rows


def rig_table() -> str:
    return _table(["name", "default", "unit", "allowed", "description", "source"], _parameter_rows(RIG_PARAMETERS))


def controller_table() -> str:
    users: dict[str, list[str]] = {}
    union: dict[str, Parameter] = {}
    for controller, table in CONTROLLER_PARAMETERS.items():
        for name, p in table.items():
            if name in union and union[name] != p:
                raise RuntimeError(f"parameter {name!r} differs between controllers")
            union.setdefault(name, p)
            users.setdefault(name, []).append(controller)
    return _table(["name", "default", "unit", "allowed", "controllers", "description", "source"],
                  _parameter_rows(union.values(), lambda p: ", ".join(users[p.name])))


def reference_table() -> str:
    return _table(["name", "default", "unit", "allowed", "description", "source"],
                  _parameter_rows(REFERENCE_PARAMETERS.values()))


def inteco_table() -> str:
    model = IntecoPolynomial()
    return _table(["coefficient", "value"],
                  [[f"`{f.name}`", _number(getattr(model, f.name))] for f in dataclasses.fields(model)])


def road_table() -> str:
    return _table(["road", "code", "factor (on h(vr) of LuGre, on mu of the Inteco curve)"],
                  [[f'"{road}"', str(i), _number(f)] for i, (road, f) in enumerate(ROAD_CONDITIONS.items())])


def profile_table() -> str:
    """The road profile's parameters; the per-segment ones once, for a segment k (those of k = 2)."""
    def generic(p: Parameter) -> Parameter:
        text = p.description.replace("segment 2", "segment k").replace("segment 1", "segment k-1")
        return dataclasses.replace(p, name=p.name.replace("_2", "_k"), description=text.replace("start_2", "start_k"))

    rows = [p for p in ROAD_PARAMETERS if not p.name[-1].isdigit()]
    rows += [generic(PROFILE_PARAMETERS[f"{name}_2"]) for name in ("surface", "scale", "start", "ramp")]
    table = _table(["name", "default", "unit", "allowed", "description", "source"], _parameter_rows(rows))
    return table + (f"\n`surface_k`, `scale_k`: k = 1 .. {MAX_SEGMENTS}; `start_k`, `ramp_k`: k = 2 .. "
                    f"{MAX_SEGMENTS} (segment 1 lies under the wheel from the start).\n")


def peak_table() -> str:
    roads = list(ROAD_CONDITIONS)
    peaks = {road: velocity_table(road) for road in roads}
    header = ["V [m/s]"] + [f"{road}: lambda*, mu*" for road in roads]
    rows = []
    for i, first in enumerate(peaks[roads[0]]):
        row = [_number(first.speed)]
        for road in roads:
            peak = peaks[road][i]
            if not (math.isclose(peak.speed, first.speed) and math.isfinite(peak.slip)):
                raise RuntimeError("peak tables of the roads are not on the same speeds")
            row.append(f"{peak.slip:.4f}, {peak.mu:.4f}")
        rows.append(row)
    return _table(header, rows)


def tables() -> dict[str, str]:
    """Block name -> its generated Markdown."""
    return {"rig": rig_table(), "controllers": controller_table(), "reference": reference_table(),
            "inteco": inteco_table(), "roads": road_table(), "peaks": peak_table(), "profile": profile_table()}


def render(text: str, generated: dict[str, str] | None = None) -> str:
    """``text`` with every generated block replaced by its current content.

    Raises ``ValueError`` if a block of :func:`tables` is missing from ``text`` or ``text`` holds an
    unknown block.
    """
    generated = tables() if generated is None else generated
    found = [m.group("name") for m in _BLOCK.finditer(text)]
    missing = sorted(set(generated) - set(found))
    unknown = sorted(set(found) - set(generated))
    if missing or unknown or len(found) != len(set(found)):
        raise ValueError(f"generated blocks: missing {missing}, unknown {unknown}, found {found}")
    return _BLOCK.sub(lambda m: m.group(1) + generated[m.group("name")] + m.group(4), text)


def stale(text: str, generated: dict[str, str] | None = None) -> list[str]:
    """Names of the generated blocks of ``text`` whose content differs from what :func:`tables` gives."""
    generated = tables() if generated is None else generated
    render(text, generated)                       # raises on missing or unknown blocks
    return [m.group("name") for m in _BLOCK.finditer(text) if m.group("body") != generated[m.group("name")]]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="only check; exit 1 if a block is stale")
    ap.add_argument("--file", type=Path, default=MODEL_MD, help="the document (default docs/MODEL.md)")
    args = ap.parse_args(argv)
    text = args.file.read_text(encoding="utf-8")
    generated = tables()
    if args.check:
        names = stale(text, generated)
        if names:
            print(f"{args.file}: stale generated blocks: {', '.join(names)} (run python docs/make_model_tables.py)")
            return 1
        return 0
    new = render(text, generated)
    if new != text:
        args.file.write_text(new, encoding="utf-8")
        print(f"{args.file}: updated")
    return 0


if __name__ == "__main__":
    sys.exit(main())
