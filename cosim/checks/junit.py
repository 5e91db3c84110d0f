"""JUnit XML, the test report CI servers show (Jenkins, GitLab, GitHub Actions' test reporters, Azure).

One ``<testsuite>`` per group (e.g. ``fmus``, ``systems``), one ``<testcase>`` per case with its time;
a case that did not match gets a ``<failure>`` (its problems as the text, the first as the message),
one that could not run an ``<error>``. Files to look at (pictures of what differs) are listed in
``<system-out>`` as ``[[ATTACHMENT|<absolute path>]]``, the form Jenkins' and GitLab's JUnit readers
turn into links.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence
from xml.etree import ElementTree as ET


@dataclass
class TestCase:
    group: str
    name: str
    seconds: float
    problems: list[str] = field(default_factory=list)
    error: bool = False
    attachments: list[Path] = field(default_factory=list)
    summary: str = ""


def document(suite: str, cases: Sequence[TestCase]) -> ET.ElementTree:
    """The JUnit XML tree of ``cases`` under the name ``suite``."""
    root = ET.Element("testsuites", name=suite)
    groups: dict[str, list[TestCase]] = {}
    for case in cases:
        groups.setdefault(case.group, []).append(case)
    for group, members in groups.items():
        failures = sum(bool(c.problems) and not c.error for c in members)
        errors = sum(c.error for c in members)
        node = ET.SubElement(root, "testsuite", name=f"{suite}.{group}", tests=str(len(members)),
                             failures=str(failures), errors=str(errors), skipped="0",
                             time=f"{sum(c.seconds for c in members):.3f}")
        for case in members:
            item = ET.SubElement(node, "testcase", classname=f"{suite}.{group}", name=case.name,
                                 time=f"{case.seconds:.3f}")
            if case.problems:
                kind = "error" if case.error else "failure"
                tag = ET.SubElement(item, kind, message=case.problems[0][:500], type="simulation" if case.error
                                    else "mismatch")
                tag.text = "\n".join(case.problems)
            lines = ([case.summary] if case.summary else []) + [
                f"[[ATTACHMENT|{os.path.abspath(p)}]]" for p in case.attachments]
            if lines:
                ET.SubElement(item, "system-out").text = "\n".join(lines)
    totals = {k: sum(int(s.get(k, "0")) for s in root) for k in ("tests", "failures", "errors")}
    root.attrib.update({k: str(v) for k, v in totals.items()})
    root.set("time", f"{sum(c.seconds for c in cases):.3f}")
    ET.indent(root)
    return ET.ElementTree(root)


def write(path: str | os.PathLike, suite: str, cases: Sequence[TestCase]) -> None:
    document(suite, cases).write(path, encoding="utf-8", xml_declaration=True)
