"""Safe XML parsing: the one reader of every XML file sumo_grid opens (scenarios, SUMO
networks and route files).

A document is parsed without entity expansion, DTD loading or network access, and one
that declares a DOCTYPE or an entity is refused before it is parsed at all; a schema, when
given, is checked, the first violation named with its line and a spelling suggestion.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

from lxml import etree

from sumo_grid.scenario.errors import ScenarioError
from sumo_grid.scenario.spelling import suggestion

_FORBIDDEN = re.compile(rb"<!(DOCTYPE|ENTITY)", re.IGNORECASE)


def _parser() -> etree.XMLParser:
    return etree.XMLParser(
        resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False,
        huge_tree=False,
    )


@functools.cache
def _schema(path: Path) -> etree.XMLSchema:
    return etree.XMLSchema(etree.parse(str(path), _parser()))


def parse_xml(path: Path, schema: Path | None = None, what: str = "file",
              remedy: str | None = None) -> etree._ElementTree:
    """Parse ``path`` safely and validate it against ``schema``; raise ``ScenarioError``
    (``remedy``: what to do about a schema violation; default: make it valid against
    the schema)."""
    if not path.is_file():
        raise ScenarioError(path, None, None, f"{what} not found", "check the path and file name")
    data = path.read_bytes()
    bad = _FORBIDDEN.search(data)
    if bad:
        line = data.count(b"\n", 0, bad.start()) + 1
        raise ScenarioError(
            path, line, None, "DOCTYPE and ENTITY declarations are not allowed (never expanded)",
            "remove the <!DOCTYPE ...> block and write the values out",
        )
    try:
        tree = etree.ElementTree(etree.fromstring(data, _parser(), base_url=str(path)))
    except etree.XMLSyntaxError as err:
        line = err.lineno or None
        raise ScenarioError(path, line, None, f"malformed XML ({err.msg})",
                            "fix the XML syntax at that line") from None
    if schema is not None:
        xsd = _schema(schema)
        if not xsd.validate(tree):
            first = xsd.error_log[0]
            match = re.match(r"Element '([^']+)'", first.message)
            element = match.group(1) if match else None
            problem = first.message.rstrip(".") + suggestion(first.message, schema)
            raise ScenarioError(path, first.line, element, problem,
                                remedy or f"make it valid against {schema.name}")
    return tree
