"""``sumo-grid validate``, ``sumo-grid list`` and ``sumo-grid build-networks``: real files,
real loader, the CLI's exit codes; and the closest allowed name for a typo."""

from __future__ import annotations

import filecmp
import subprocess
import sys
from pathlib import Path

import pytest

from sumo_grid.scenario import ScenarioError, load_scenario
from sumo_grid.scenario.shipped import scenarios_dir, shipped_networks, shipped_scenarios


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sumo_grid.run", *args], capture_output=True,
                          text=True, timeout=300, check=False)


def typo(tmp_path: Path, old: str, new: str) -> Path:
    """A copy of the shipped 4lane scenario with ``old`` replaced by ``new``."""
    text = (scenarios_dir() / "4lane.xml").read_text()
    assert old in text
    (tmp_path / "4lane.rou.xml").write_text((scenarios_dir() / "4lane.rou.xml").read_text())
    path = tmp_path / "typo.xml"
    path.write_text(text.replace(old, new))
    return path


def line_of(path: Path, needle: str) -> int:
    """The 1-based line of ``path`` holding ``needle`` (where the error must point)."""
    return next(i for i, ln in enumerate(path.read_text().splitlines(), 1) if needle in ln)


def test_a_typod_attribute_suggests_the_closest_allowed_name(tmp_path):
    path = typo(tmp_path, 'decision_period="1.0"', 'decision_periodd="1.0"')
    line = line_of(path, "decision_periodd")
    with pytest.raises(ScenarioError, match=rf"typo\.xml:{line}: .*did you mean 'decision_period'"):
        load_scenario(path)


def test_an_agent_attribute_from_an_attribute_group_is_suggested(tmp_path):
    path = typo(tmp_path, '<agent preferred_lane="3"/>', '<agent prefered_lane="3"/>')
    with pytest.raises(ScenarioError, match="did you mean 'preferred_lane'"):
        load_scenario(path)


def test_a_typod_element_suggests_the_expected_one(tmp_path):
    path = typo(tmp_path, "<timing ", "<timming ")
    with pytest.raises(ScenarioError, match="did you mean 'timing'"):
        load_scenario(path)


def test_a_name_far_from_every_allowed_one_gets_no_guess(tmp_path):
    path = typo(tmp_path, 'decision_period="1.0"', 'zzz="1.0"')
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert "did you mean" not in str(err.value)


def test_validate_good_and_bad_files(tmp_path):
    bad = typo(tmp_path, 'decision_period="1.0"', 'decision_periodd="1.0"')
    good = scenarios_dir() / "exit.xml"
    ok = cli("validate", str(good), "4lane")
    assert ok.returncode == 0, ok.stderr
    lines = ok.stdout.strip().splitlines()
    assert len(lines) == 2 and all(": ok (" in ln for ln in lines)
    assert "sumo and highway" in lines[1]
    mixed = cli("validate", str(good), str(bad))
    assert mixed.returncode == 2
    errors = [ln for ln in mixed.stderr.splitlines() if ln.strip()]
    assert len(errors) == 1 and errors[0].startswith(
        f"error: {bad}:{line_of(bad, 'decision_periodd')}:"), mixed.stderr
    assert "Fix:" in errors[0] and "Traceback" not in mixed.stderr
    assert mixed.stdout.count(": ok (") == 1  # the good file is still reported
    none = cli("validate")
    assert none.returncode == 2 and "Fix:" in none.stderr


def test_list_names_every_shipped_scenario_and_network():
    proc = cli("list")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    for name in [*shipped_scenarios(), *shipped_networks()]:
        assert any(ln.split()[:1] == [name] for ln in lines), name
    networks = lines[lines.index(next(ln for ln in lines if ln.startswith("networks"))):]
    exit_line = next(ln for ln in networks if ln.split()[:1] == ["exit"])
    assert "splits at edge" in exit_line


def test_build_networks_rebuilds_a_shipped_network_elsewhere(tmp_path):
    from sumo_grid.scenario.shipped import networks_dir

    proc = cli("build-networks", "3lane", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert filecmp.cmp(tmp_path / "3lane.net.xml", networks_dir() / "3lane.net.xml",
                       shallow=False)
    missing = cli("build-networks", "nope", "--out", str(tmp_path))
    assert missing.returncode == 2 and missing.stderr.startswith("error: ")
