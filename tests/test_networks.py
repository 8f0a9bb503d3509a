"""Shipped networks are built from their plain-XML sources, reproducibly."""

from __future__ import annotations

import pytest

from sumo_grid.scenario import ScenarioError, load_network
from sumo_grid.scenario.loader import NETWORKS_DIR
from sumo_grid.scenario.network_build import build_network, build_sources

NAMES = sorted(p.name[: -len(".nod.xml")] for p in NETWORKS_DIR.glob("*.nod.xml"))


@pytest.mark.parametrize("name", NAMES)
def test_rebuild_reproduces_committed_net(tmp_path, name):
    out = build_sources(NETWORKS_DIR, name, tmp_path / f"{name}.net.xml")
    assert out.read_text() == (NETWORKS_DIR / f"{name}.net.xml").read_text()


def test_4lane_is_a_straight_highway():
    net = load_network(NETWORKS_DIR / "4lane.net.xml")
    assert net.edges == {"highway": 4} and net.straight and net.features == ()
    assert net.edge_lengths["highway"] == 2500.0 and net.lane_width == 4.0


def test_bad_plain_xml_is_reported(tmp_path):
    nodes = tmp_path / "x.nod.xml"
    nodes.write_text('<nodes><node id="a" x="0" y="0"/></nodes>')
    edges = tmp_path / "x.edg.xml"
    edges.write_text('<edges><edge id="e" from="a" to="missing"/></edges>')
    with pytest.raises(ScenarioError, match="netconvert failed"):
        build_network(nodes, edges, tmp_path / "x.net.xml")
    assert not (tmp_path / "x.net.xml").exists()
