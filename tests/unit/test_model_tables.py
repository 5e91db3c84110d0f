"""docs/MODEL.md's generated tables equal what docs/make_model_tables.py renders from the code now.

The expected content is the code's own tables (plant.parameters.RIG_PARAMETERS,
controllers.parameters.CONTROLLER_PARAMETERS and REFERENCE_PARAMETERS, the Inteco coefficients, the
road factors, the velocity-reference peak table), so a changed default, unit, range or source that is
not regenerated into the document fails here. Fix: ``python docs/make_model_tables.py``.
"""
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MODEL_MD = ROOT / "docs" / "MODEL.md"


@pytest.fixture(scope="module")
def make_tables():
    spec = importlib.util.spec_from_file_location("make_model_tables", ROOT / "docs" / "make_model_tables.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generated_tables_are_current(make_tables):
    text = MODEL_MD.read_text(encoding="utf-8")
    assert make_tables.stale(text) == [], "docs/MODEL.md is stale: run python docs/make_model_tables.py"
    assert make_tables.render(text) == text


def test_every_parameter_is_in_the_document(make_tables):
    """Every parameter name of the code's tables appears as a row of docs/MODEL.md."""
    from controllers.parameters import CONTROLLER_PARAMETERS, REFERENCE_PARAMETERS
    from plant.parameters import RIG_PARAMETERS

    text = MODEL_MD.read_text(encoding="utf-8")
    names = {p.name for p in RIG_PARAMETERS} | set(REFERENCE_PARAMETERS)
    names |= {name for table in CONTROLLER_PARAMETERS.values() for name in table}
    missing = sorted(name for name in names if f"| `{name}` |" not in text)
    assert missing == []


def test_stale_block_is_detected(make_tables):
    """A hand edit inside a generated block is reported by name, and rendering restores the block."""
    text = MODEL_MD.read_text(encoding="utf-8")
    edited = text.replace("| `r1` | 0.0995 |", "| `r1` | 0.1 |", 1)
    assert edited != text
    assert make_tables.stale(edited) == ["rig"]
    assert make_tables.render(edited) == text


def test_required_sections(make_tables):
    """The section headings other files cite."""
    headings = [line[3:] for line in MODEL_MD.read_text(encoding="utf-8").splitlines() if line.startswith("## ")]
    assert headings == ["The rig", "Parameters", "Friction", "Controllers", "Gray predictor", "Reference slip",
                        "Roads that change",
                        "Sampling conventions", "Measurement noise and sensors",
                        "Readings where the paper is silent", "The paper's experiment"]
