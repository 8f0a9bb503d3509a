"""The scenario format's reference page, ``docs/scenario-format.md``, written from its two
sources: the schema (``scenario.xsd``: every element and attribute, its type, its meaning
as ``xs:documentation``, its unit as ``sg:unit`` and the checks made at load as
``xs:documentation source="check"``) and the model (``scenario/model.py``: each default is
its dataclass field's, each bound its ``LIMITS`` entry).

    python -m sumo_grid.scenario.reference                 # (re)write docs/scenario-format.md
    python -m sumo_grid.scenario.reference --check         # exit 1 if the page is stale

A test regenerates the page and compares, so the page cannot drift from the schema.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lxml import etree

from sumo_grid.scenario import model
from sumo_grid.scenario.loader import SCHEMA_PATH

XS = "{http://www.w3.org/2001/XMLSchema}"
SG = "{urn:sumo-grid:scenario}"
PAGE = Path("docs") / "scenario-format.md"
"""Where the page lives in the repository."""

DEFAULTS_FROM: dict[str, type] = {
    "timing": model.Timing, "traffic": model.Traffic, "vtype": model.VehicleType,
    "population": model.Population, "agent": model.AgentSpec, "group": model.AgentSpec,
    "reward": model.RewardConfig, "observation": model.ObservationConfig,
    "actions": model.Scenario,
}
"""The dataclass whose field of the attribute's name holds an element's defaults (an
``sg:default`` in the schema says it in words where no field does)."""

BUILTIN_TYPES = {
    "xs:string": "text", "xs:double": "number", "xs:boolean": "true or false",
    "xs:positiveInteger": "integer >= 1", "xs:nonNegativeInteger": "integer >= 0",
}


@dataclass(frozen=True)
class Attribute:
    """One attribute of an element, as the page lists it."""

    name: str
    type: str
    meaning: str
    unit: str
    default: str
    bounds: str


@dataclass(frozen=True)
class Element:
    """One element of the format, its attributes and the checks made on it at load."""

    path: tuple[str, ...]
    meaning: str
    occurs: str
    attributes: tuple[Attribute, ...]
    checks: tuple[str, ...]


def _fill(text: str) -> str:
    """A schema text with its ``{max:KEY}`` (upper bound of ``LIMITS[KEY]``) and
    ``{model:NAME}`` (a constant of ``scenario.model``) placeholders filled in."""
    out = text
    while "{" in out:
        start = out.index("{")
        end = out.index("}", start)
        kind, _, key = out[start + 1:end].partition(":")
        value = model.LIMITS[key][1] if kind == "max" else getattr(model, key)
        out = f"{out[:start]}{_number(value)}{out[end + 1:]}"
    return " ".join(out.split())


def _number(value: Any) -> str:
    if isinstance(value, float) and value.is_integer() and abs(value) >= 1e5:
        return str(int(value))  # 1000000, not 1e+06
    return f"{value:g}" if isinstance(value, float) else str(value)


def _docs(node: etree._Element) -> tuple[str, tuple[str, ...]]:
    """(meaning, checks) of a schema node's ``xs:annotation``."""
    notes = node.findall(f"{XS}annotation/{XS}documentation")
    meaning = " ".join(_fill(d.text or "") for d in notes if d.get("source") is None)
    checks = tuple(_fill(d.text or "") for d in notes if d.get("source") == "check")
    return meaning, checks


class Schema:
    """The scenario schema, read for its reference."""

    def __init__(self, path: Path = SCHEMA_PATH) -> None:
        self.root = etree.parse(str(path)).getroot()
        self.complex = {t.get("name"): t for t in self.root.findall(f"{XS}complexType")}
        self.simple = {t.get("name"): t for t in self.root.findall(f"{XS}simpleType")}
        self.groups = {g.get("name"): g for g in self.root.findall(f"{XS}attributeGroup")}

    def type_text(self, name: str | None, node: etree._Element | None = None) -> str:
        """A simple type in words (its restriction's facets, list or union)."""
        if name in BUILTIN_TYPES:
            return BUILTIN_TYPES[name]
        node = self.simple[name] if node is None else node
        if (lst := node.find(f"{XS}list")) is not None:
            return f"space-separated {self.type_text(lst.get('itemType'))} values"
        if (union := node.find(f"{XS}union")) is not None:
            return " or ".join(self.type_text(m) for m in union.get("memberTypes").split())
        rest = node.find(f"{XS}restriction")
        base = rest.get("base")
        words = (self.type_text(None, rest.find(f"{XS}simpleType")) if base is None
                 else self.type_text(base))
        facets = {"minExclusive": "> {}", "minInclusive": ">= {}", "pattern": "matching `{}`",
                  "minLength": "(at least {})"}
        enums = [e.get("value") for e in rest.findall(f"{XS}enumeration")]
        if enums:
            return " | ".join(f"`{e}`" for e in enums)
        extra = [facets[f.tag[len(XS):]].format(f.get("value")) for f in rest
                 if isinstance(f.tag, str) and f.tag[len(XS):] in facets]
        if name == "laneIndex":
            return "lane index (integer >= 0; 0 = rightmost)"
        return " ".join([words, *extra])

    def attributes(self, ctype: etree._Element) -> list[etree._Element]:
        """The attributes of a complex type, attribute groups expanded, in order."""
        out = []
        for node in ctype:
            if node.tag == f"{XS}attribute":
                out.append(node)
            elif node.tag == f"{XS}attributeGroup":
                out += self.groups[node.get("ref")].findall(f"{XS}attribute")
        return out

    def elements(self) -> list[Element]:
        """Every element of the format, depth first from ``<scenario>``."""
        top = self.root.find(f"{XS}element")
        return self._walk(top, top.find(f"{XS}complexType"), ())

    def _walk(self, node: etree._Element, ctype: etree._Element | None,
              parent: tuple[str, ...]) -> list[Element]:
        path = (*parent, node.get("name"))
        if ctype is None:  # a text element
            meaning, checks = _docs(node)
            return [Element(path, meaning or "Free text.", _occurs(node), (), checks)]
        meaning, checks = _docs(ctype)
        if not meaning:  # an element with an anonymous type documents itself
            meaning, checks = _docs(node)
        attrs = tuple(self._attribute(path[-1], a) for a in self.attributes(ctype))
        out = [Element(path, meaning, _occurs(node), attrs, checks)]
        for child in ctype.iter(f"{XS}element"):
            if child is node:
                continue
            type_name = child.get("type")
            child_type = self.complex.get(type_name) if type_name else None
            out += self._walk(child, child_type, path)
        return out

    def _attribute(self, element: str, node: etree._Element) -> Attribute:
        name = node.get("name")
        meaning, _ = _docs(node)
        return Attribute(name=name, type=self.type_text(node.get("type")), meaning=meaning,
                         unit=node.get(f"{SG}unit", ""),
                         default=_default(element, name, node),
                         bounds=_bounds(element, name))


def _occurs(node: etree._Element) -> str:
    parent = node.getparent()
    if parent is not None and parent.tag == f"{XS}choice":  # one of several, repeated
        names = " or ".join(f"`<{c.get('name')}>`" for c in parent.findall(f"{XS}element"))
        return f"one or more of {names} in all"
    low, high = node.get("minOccurs", "1"), node.get("maxOccurs", "1")
    if high == "unbounded":
        return "any number" if low == "0" else "one or more"
    return "optional" if low == "0" else "required"


def _default(element: str, name: str, node: etree._Element) -> str:
    """An attribute's default: required, the schema's ``sg:default``, or its model field's."""
    if node.get("use") == "required":
        return "required"
    if node.get(f"{SG}default") is not None:
        return node.get(f"{SG}default")
    cls = DEFAULTS_FROM.get(element)
    fields = {f.name: f for f in dataclasses.fields(cls)} if cls else {}
    if name not in fields:
        return "none"
    f = fields[name]
    value = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
    if value is None or value == ():
        return "none"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, tuple):
        return " ".join(_number(v) for v in value)
    return _number(value)


def _bounds(element: str, name: str) -> str:
    """``LIMITS`` of ``element.name`` (a list attribute: of each of its values)."""
    for key, each in ((f"{element}.{name}", ""), (f"{element}.{name.rstrip('s')}", "each ")):
        if key in model.LIMITS:
            lo, hi = model.LIMITS[key]
            return f"{each}[{_number(lo)}, {_number(hi)}]"
    return ""


def limits_elsewhere(elements: list[Element]) -> list[str]:
    """``LIMITS`` keys that bound no attribute of their own (a derived quantity)."""
    named = {f"{e.path[-1]}.{a.name}" for e in elements for a in e.attributes}
    named |= {k.rstrip("s") for k in named}
    return [k for k in model.LIMITS if k not in named]


def _cell(text: str) -> str:
    return (text or "-").replace("|", "\\|")


def page(schema_path: Path = SCHEMA_PATH) -> str:
    """The reference page's markdown."""
    schema = Schema(schema_path)
    elements = schema.elements()
    lines = [
        "# The scenario format",
        "",
        "<!-- Generated by `python -m sumo_grid.scenario.reference` from "
        "sumo_grid/scenario/scenario.xsd and LIMITS in sumo_grid/scenario/model.py; "
        "edit those, not this page. -->",
        "",
        "A scenario is one XML file, validated against `sumo_grid/scenario/scenario.xsd` and "
        "then by the loader (`sumo_grid.load_scenario`, `sumo-grid validate FILE`). **Lane "
        "indices are SUMO's: 0 is the rightmost lane.** Files a scenario names are relative "
        "to its folder and must stay inside it. An attribute left out takes its default; "
        "every number must lie within its bounds (`LIMITS`), and a file that breaks a check "
        "below is refused with one error naming the file, the line, the element and the fix.",
        "",
        "Elements: " + ", ".join(f"[`<{e.path[-1]}>`](#{'-'.join(e.path)})" for e in elements)
        + ".",
        "",
    ]
    for e in elements:
        lines += [f'<a id="{"-".join(e.path)}"></a>', "",
                  f"## `{' > '.join(f'<{p}>' for p in e.path)}`", "",
                  f"{e.meaning} ({e.occurs})", ""]
        if e.path[-1] == "range":
            ranges = ", ".join(f"{k} [{_number(lo)}, {_number(hi)}]"
                               for k, (lo, hi) in model.DEFAULT_FEATURE_RANGES.items())
            lines += [f"A feature without a range uses highway-env's: {ranges}; y +- lane "
                      "width x lanes.", ""]
        if e.attributes:
            lines += ["| attribute | meaning | type | unit | default | bounds |",
                      "|---|---|---|---|---|---|"]
            lines += [f"| `{a.name}` | {_cell(a.meaning)} | {_cell(a.type)} | {_cell(a.unit)} "
                      f"| {_cell(a.default)} | {_cell(a.bounds)} |" for a in e.attributes]
            lines.append("")
        if e.checks:
            lines += ["Checked at load:", ""] + [f"- {c}" for c in e.checks] + [""]
    derived = limits_elsewhere(elements)
    if derived:
        lines += ["## Derived bounds", "",
                  "| quantity | bounds |", "|---|---|"]
        lines += [f"| `{k}` | [{_number(model.LIMITS[k][0])}, {_number(model.LIMITS[k][1])}] |"
                  for k in derived]
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Write the page (or, with ``--check``, say whether it is up to date)."""
    parser = argparse.ArgumentParser(prog="python -m sumo_grid.scenario.reference",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=PAGE, help=f"the page (default {PAGE})")
    parser.add_argument("--check", action="store_true",
                        help="compare instead of writing: exit 1 when the page is stale")
    args = parser.parse_args(argv)
    text = page()
    if args.check:
        current = args.out.read_text() if args.out.is_file() else ""
        if current != text:
            print(f"error: {args.out} is not what the schema and LIMITS give. Fix: python -m "
                  "sumo_grid.scenario.reference", file=sys.stderr)
            return 1
        print(f"{args.out}: up to date")
        return 0
    from sumo_grid.atomic import write_text_atomic

    write_text_atomic(args.out, text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
