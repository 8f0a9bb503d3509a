"""Typed, bounded reads of a scenario element's attributes: every number within
``scenario.model.LIMITS``, every default the dataclasses' (``field_default``), every
failure a ``ScenarioError`` naming the file, line and element.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from lxml import etree

from sumo_grid.scenario.errors import ScenarioError
from sumo_grid.scenario.model import LIMITS, Network


def field_default(cls: type, name: str) -> Any:
    """The default of dataclass field ``name``: the one place a scenario default lives."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default


class AttributeReader:
    """Typed, bounded attribute reads that fail with the file, line and element."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, elem: etree._Element, problem: str, remedy: str) -> ScenarioError:
        """The error for ``elem`` of this file."""
        return ScenarioError(self.path, elem.sourceline, elem.tag, problem, remedy)

    def _bounded(self, elem: etree._Element, attr: str, value: float, key: str) -> float:
        lo, hi = LIMITS[key]
        if not math.isfinite(value):
            raise self.fail(elem, f"{attr}={elem.get(attr)!r} is not a finite number",
                            f"give {attr} a finite number in [{lo:g}, {hi:g}]")
        if not lo <= value <= hi:
            raise self.fail(elem, f"{attr}={elem.get(attr)!r} is outside [{lo:g}, {hi:g}]",
                            f"give {attr} a value in [{lo:g}, {hi:g}] (the documented limits, "
                            "sumo_grid/scenario/model.py LIMITS)")
        return value

    def num(self, elem: etree._Element | None, attr: str, default: float) -> float:
        """A float attribute within ``LIMITS``, or ``default`` when absent."""
        if elem is None or elem.get(attr) is None:
            return default
        return self._bounded(elem, attr, float(elem.get(attr)), f"{_tag(elem)}.{attr}")

    def count(self, elem: etree._Element | None, attr: str, default: int) -> int:
        """An integer attribute within ``LIMITS``, or ``default`` when absent."""
        if elem is None or elem.get(attr) is None:
            return default
        return int(self._bounded(elem, attr, xsd_integer(elem.get(attr)),
                                 f"{_tag(elem)}.{attr}"))

    @staticmethod
    def boolean(elem: etree._Element | None, attr: str, default: bool) -> bool:
        """An xs:boolean (XSD collapses whitespace: ``" true "`` is true)."""
        if elem is None or elem.get(attr) is None:
            return default
        return elem.get(attr).strip() in ("true", "1")

    def edges(self, elem: etree._Element, attr: str, network: Network,
              what: str) -> tuple[str, ...]:
        """A space-separated edge list: every edge in the network, none repeated."""
        edges = tuple(elem.get(attr, "").split())
        for edge in edges:
            if edge not in network.edges:
                raise self.fail(elem, f"{what} edge {edge!r} is not in {network.net_file.name}",
                                f"use edges of the network: {', '.join(network.edges)}")
        repeated = sorted({e for e in edges if edges.count(e) > 1})
        if repeated:
            raise self.fail(elem, f"{what} repeats edge(s) {', '.join(repeated)}: SUMO's "
                            "vehicles would leave where the twin drives the road twice",
                            "name every edge of the route once, in driving order")
        return edges

    def lane(self, elem: etree._Element | None, attr: str, lanes: int) -> int | None:
        """A lane index of the population's route (0 = rightmost), or None."""
        if elem is None or elem.get(attr) is None:
            return None
        lane = xsd_integer(elem.get(attr))
        if lane >= lanes:
            raise self.fail(elem, f"{attr}={lane} does not exist: the route has lanes "
                            f"0..{lanes - 1} (0 is the rightmost)",
                            f"use a lane index below {lanes}")
        return lane


def xsd_integer(text: str) -> int:
    """An XSD-validated integer attribute: the one parsing rule for lanes and counts (XSD
    collapses whitespace and allows a sign and leading zeros: ``" +02 "`` is 2)."""
    return int(text.strip())


def _tag(elem: etree._Element) -> str:
    return elem.tag if isinstance(elem.tag, str) else ""
