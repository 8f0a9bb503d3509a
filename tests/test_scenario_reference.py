"""The scenario reference page (docs/scenario-format.md) is what the schema and LIMITS
give: regenerated and compared, so a schema or limit change without the page fails here."""

from __future__ import annotations

from pathlib import Path

import pytest
from lxml import etree

from sumo_grid.scenario import model, reference
from sumo_grid.scenario.loader import SCHEMA_PATH

PAGE = Path(__file__).resolve().parents[1] / reference.PAGE


def test_the_page_is_what_the_schema_and_limits_give():
    assert PAGE.read_text() == reference.page(), (
        "docs/scenario-format.md is stale: python -m sumo_grid.scenario.reference")


def test_every_attribute_and_element_has_a_meaning_in_the_schema():
    elements = reference.Schema().elements()
    undocumented = [f"{e.path[-1]}.{a.name}" for e in elements for a in e.attributes
                    if not a.meaning]
    undocumented += ["/".join(e.path) for e in elements if not e.meaning]
    assert not undocumented, f"add xs:documentation to {undocumented} in scenario.xsd"
    # Every attribute the schema declares is on the page, once.
    declared = etree.parse(str(SCHEMA_PATH)).getroot().iter(f"{reference.XS}attribute")
    listed = [a.name for e in elements for a in e.attributes]
    assert {a.get("name") for a in declared} == set(listed)


def test_every_limit_is_on_the_page():
    text = PAGE.read_text()
    for key, (lo, hi) in model.LIMITS.items():
        bound = f"[{reference._number(lo)}, {reference._number(hi)}]"
        assert bound in text, key
    assert reference.limits_elsewhere(reference.Schema().elements()) == ["timing.substeps"]


def test_a_changed_limit_makes_the_page_stale(monkeypatch, tmp_path, capsys):
    out = tmp_path / "scenario-format.md"
    assert reference.main(["--out", str(out)]) == 0
    assert reference.main(["--out", str(out), "--check"]) == 0
    monkeypatch.setitem(model.LIMITS, "vtype.length", (0.5, 31.0))
    assert "| [0.5, 31] |" in reference.page()
    assert reference.main(["--out", str(out), "--check"]) == 1
    assert capsys.readouterr().err.startswith("error: ")


@pytest.mark.parametrize(("element", "attribute", "default"), [
    ("timing", "step_length", reference._number(model.Timing().step_length)),
    ("reward", "collision", reference._number(model.RewardConfig().collision)),
    ("observation", "features", " ".join(model.ObservationConfig().features)),
    ("actions", "target_speeds", " ".join(f"{v:g}" for v in model.Scenario.target_speeds)),
    ("timing", "duration", "required"),  # use="required" in the schema
    ("population", "route", "the network's only edge")])  # the schema's sg:default
def test_defaults_come_from_the_model_or_the_schema(element, attribute, default):
    rows = {(e.path[-1], a.name): a for e in reference.Schema().elements() for a in e.attributes}
    assert rows[element, attribute].default == default
