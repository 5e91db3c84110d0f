"""The text of the report: Markdown templates (``cosim/report/templates/*.md``) filled with Jinja2.

A template is Markdown with fields: ``{{ name }}`` is a value of the section's analysis (or one of
:data:`CONSTANTS`), ``{{ x|fmt(".3f") }}`` formats a number the way Python's ``format`` does, and
``{% if %}``/``{% for %}`` choose and repeat text. Two rules keep the templates readable:

* an indented line continues the line above (joined with one space, as Markdown renders a wrapped
  paragraph), so a long paragraph or list item can be wrapped in the template and still be one line
  of REPORT.md;
* a line that holds nothing but ``{% ... %}`` or ``{# ... #}`` tags leaves no line behind.

Besides ``fmt``, the filters ``sci`` (shortest form, no padded exponent), ``duration`` (seconds in
minutes and seconds), ``cell`` (text of a Markdown table cell) and ``basename``, and the function
``param(controller, name)`` (a controller parameter's default) are there; ``macros.md`` holds the shared
pieces (a picture or the note that it is missing, the first n seeds in words, a robustness verdict in
words). A field that the analysis does not provide is an error (``StrictUndefined``), not an empty string.
Jinja2 is used rather than ``str.format`` because the text needs conditions and loops (a claim that
holds or not, one sentence per reading) and it is already installed with Dask's ``distributed``.
"""
from __future__ import annotations

import functools
import re
from pathlib import Path
from typing import Any, Mapping

import jinja2
from jinja2.ext import Extension

from controllers.parameters import CONTROLLER_PARAMETERS, V_MIN

from .. import metrics
from ..sweep.progress import duration
from . import analysis, config

#: The folder of the templates (package data).
FOLDER = Path(__file__).resolve().parent / "templates"

#: The model and report values every template may quote, by the names of their home modules.
CONSTANTS: dict[str, Any] = {
    **{name: getattr(metrics, name) for name in ("SETTLING_BAND", "TRANSIENT", "LOW_SPEED")},
    **{name: getattr(analysis, name) for name in ("APPROACH_SLIP", "FAST_SPEED", "LEAD_WINDOW", "LOCK_SLIP",
                                                  "SLOW_SPEED")},
    **{name: getattr(config, name) for name in (
        "CONSISTENT", "CONTROL_DELTA", "DEFAULT_H", "DEFAULT_N", "DISTANCE_TOLERANCE", "LABELS", "LOCKED_V_MIN",
        "NEAR_REFERENCE",
        "PAPER_NOISE_POWER", "REF_SLIP", "STEP", "STOP_SPEED", "SYSTEM_STOP_TIME", "TORQUE_MAX", "TRACK_FRACTION",
        "V0_KMH", "V_EPS", "V_EPS_ALT")},
    "V_MIN": V_MIN,
}

_CONTINUATION = re.compile(r"(?<=\S)[ \t]*\n[ \t]+(?=\S)")
_TAG = r"\{%(?:(?!%\}).)*%\}|\{#(?:(?!#\}).)*#\}"
_TAG_LINE = re.compile(rf"^[ \t]*(?P<tags>(?:{_TAG})+)[ \t]*\n", re.MULTILINE | re.DOTALL)


class MarkdownLines(Extension):
    """The two line rules of the module docstring, applied to a template's source before Jinja2 reads it."""

    def preprocess(self, source: str, name: str | None, filename: str | None = None) -> str:
        return _TAG_LINE.sub(r"\g<tags>", _CONTINUATION.sub(" ", source))


def param(controller: str, name: str) -> Any:
    """The default of a controller parameter (the value of the paper's scenario)."""
    return CONTROLLER_PARAMETERS[controller][name].value


def md_cell(value: Any) -> str:
    """``value`` as the text of a Markdown table cell (a ``|`` escaped, no line break)."""
    return str(value).replace("|", "\\|").replace("\n", " ")


@functools.cache
def environment(folder: Path = FOLDER) -> jinja2.Environment:
    """The Jinja2 environment of the report's templates: the line rules, the filters and the constants."""
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(folder), extensions=[MarkdownLines],
                             undefined=jinja2.StrictUndefined, keep_trailing_newline=True, autoescape=False)
    env.filters.update(fmt=format, sci=config.sci, duration=duration, cell=md_cell,
                       basename=lambda path: Path(path).name)
    env.globals.update(CONSTANTS, param=param)
    return env


def fill(name: str, fields: Mapping[str, Any]) -> str:
    """The text of template ``name`` (``templates/<name>.md``) with ``fields``."""
    return environment().get_template(f"{name}.md").render(fields)
