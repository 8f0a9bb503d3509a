"""A typo'd name in a scenario or SUMO file: the closest name the schema allows.

The XSD validator says that ``decision_periodd`` is not allowed, or that ``<timming>`` is
not expected, but not what was meant; ``suggestion`` adds "did you mean" from the names the
schema declares for that element (its attributes, attribute groups and base types), or from
the elements the validator lists as expected.
"""

from __future__ import annotations

import difflib
import functools
import re
from pathlib import Path

from lxml import etree

XS = "{http://www.w3.org/2001/XMLSchema}"
_UNKNOWN_ATTRIBUTE = re.compile(r"Element '([^']+)', attribute '([^']+)': The attribute")
_UNEXPECTED_ELEMENT = re.compile(r"Element '([^']+)': This element is not expected\. "
                                 r"Expected is(?: one of)? \(([^)]*)\)")


@functools.cache
def _attributes_by_element(schema: Path) -> dict[str, frozenset[str]]:
    """Element name -> every attribute name the schema allows it (all its definitions)."""
    root = etree.parse(str(schema), etree.XMLParser(resolve_entities=False, no_network=True))
    types = {t.get("name"): t for t in root.iter(f"{XS}complexType") if t.get("name")}
    groups = {g.get("name"): g for g in root.iter(f"{XS}attributeGroup") if g.get("name")}

    def names(node: etree._Element, seen: frozenset[str] = frozenset()) -> set[str]:
        found = {a.get("name") for a in node.iter(f"{XS}attribute") if a.get("name")}
        for ref in node.iter(f"{XS}attributeGroup"):
            key = (ref.get("ref") or "").split(":")[-1]
            if key in groups and key not in seen:
                found |= names(groups[key], seen | {key})
        for ext in node.iter(f"{XS}extension", f"{XS}restriction"):
            key = (ext.get("base") or "").split(":")[-1]
            if key in types and key not in seen:
                found |= names(types[key], seen | {key})
        return found

    allowed: dict[str, set[str]] = {}
    for elem in root.iter(f"{XS}element"):
        name = elem.get("name")
        if not name:
            continue
        kind = (elem.get("type") or "").split(":")[-1]
        node = types.get(kind, elem)
        allowed.setdefault(name, set()).update(names(node))
    return {k: frozenset(v) for k, v in allowed.items()}


def suggestion(message: str, schema: Path) -> str:
    """``" (did you mean 'NAME'?)"`` for the validator's ``message`` about an unknown
    attribute or element, or ``""`` when no allowed name is close."""
    close: list[str] = []
    if match := _UNKNOWN_ATTRIBUTE.search(message):
        element, attribute = match.groups()
        allowed = _attributes_by_element(schema).get(element, frozenset())
        close = difflib.get_close_matches(attribute, sorted(allowed), n=1)
    elif match := _UNEXPECTED_ELEMENT.search(message):
        element, expected = match.groups()
        close = difflib.get_close_matches(
            element, [e.strip() for e in expected.split(",") if e.strip()], n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


__all__ = ["suggestion"]
