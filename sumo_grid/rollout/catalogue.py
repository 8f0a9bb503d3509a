"""Every policy a run produced, found by its folder layout, plus the reference policies.

Layout (each learned policy is a ``load_policy`` folder: ``policy.json`` +
``policy.safetensors``):

    DIR/ippo/policies/<learner>/    IPPO experts, each driving its own vehicle (learner =
                                    agent, or its group's with ippo.learners=group)
    DIR/generalist/policy/          the GRID generalist
    DIR/baselines/{bc,airl}/policy/ the BC and AIRL generalists
    DIR/finetune/<name>/policy/     fine-tuned priors and the specialists

A policy whose folder does not exist (its method was not trained) is skipped, and
``discover`` says so; a folder that exists but does not hold a whole policy is an
``ArtifactError`` (never a silent skip), as is one whose ``policy.json`` does not read.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sumo_grid.integrity import ArtifactError
from sumo_grid.rl.learners import LearnerMap

GENERALISTS: tuple[tuple[str, str], ...] = (
    ("generalist", "generalist/policy"), ("bc", "baselines/bc/policy"),
    ("airl", "baselines/airl/policy"))
"""(name, folder under the run directory) of the policies that drive every vehicle and
are also evaluated alone (the paper's single car among traffic)."""


@dataclass(frozen=True)
class PolicyEntry:
    """One policy to evaluate."""

    name: str
    """Its name in the results: ``random``, ``ippo/agent_0``, ``generalist``,
    ``finetune/grid`` ..."""
    kind: str
    """``reference`` (built-in), ``expert`` (drives only ``agent``), ``generalist`` or
    ``finetune`` (drive every controlled vehicle)."""
    trained_in: str
    """Simulator that trained it (``none`` for a built-in)."""
    path: Path | None = None
    """Its ``load_policy`` folder (None for a built-in)."""
    agent: str | None = None
    """The vehicle an expert drives."""

    @property
    def method(self) -> str:
        """The method it belongs to (``ippo`` for every expert, else its name)."""
        return "ippo" if self.kind == "expert" else self.name


def is_policy_folder(path: Path) -> bool:
    """A folder holding a policy's two files; False where nothing is there (the method
    was not trained); an ``ArtifactError`` where something is there but not both files."""
    files = [(path / "policy.json").is_file(), (path / "policy.safetensors").is_file()]
    if all(files):
        return True
    if path.exists() or path.is_symlink():
        lacks = [n for n, ok in zip(("policy.json", "policy.safetensors"), files,
                                    strict=True) if not ok]
        raise ArtifactError(path, f"a policy folder without {' and '.join(lacks)}")
    return False


def trained_in(path: Path, default: str) -> str:
    """The ``trained_in`` of a policy folder's metadata (``default`` when it has none);
    a ``policy.json`` that does not read is an ``ArtifactError``."""
    from sumo_grid.rl.policy import read_meta

    meta: dict[str, Any] = read_meta(path)
    return str(meta.get("trained_in") or default)


def discover(run_dir: Path, agents: list[str], simulator: str,
             references: list[str]) -> tuple[list[PolicyEntry], list[str]]:
    """The policies of ``run_dir`` in study order, and one line per policy not found.

    ``simulator`` is the run's training simulator, used where a folder's metadata does
    not name one; ``references`` are built-in policy names (random, idle, ...).
    """
    entries = [PolicyEntry(name, "reference", "none") for name in references]
    skipped = []
    # Agents sharing a learner (ippo.learners=group) share its folder (learners.json).
    learners = run_dir / "ippo" / "learners.json"
    owner = dict(LearnerMap.from_json(learners.read_text()).pairs) if learners.is_file() else {}
    experts = [run_dir / "ippo" / "policies" / owner.get(a, a) for a in agents]
    found = [p for p in experts if is_policy_folder(p)]
    if len(found) == len(experts):
        entries += [PolicyEntry(f"ippo/{a}", "expert", trained_in(p, simulator), p, a)
                    for a, p in zip(agents, experts, strict=True)]
    else:
        missing = [str(p) for p in experts if not is_policy_folder(p)]
        skipped.append(f"ippo experts: no policy folder at {', '.join(missing)}")
    for name, rel in GENERALISTS:
        path = run_dir / rel
        if is_policy_folder(path):
            entries.append(PolicyEntry(name, "generalist", trained_in(path, simulator), path))
        else:
            skipped.append(f"{name}: no policy folder at {path}")
    root = run_dir / "finetune"
    tuned = sorted(p.parent for p in root.glob("*/policy") if is_policy_folder(p))
    entries += [PolicyEntry(f"finetune/{p.name}", "finetune", trained_in(p / "policy",
                                                                          simulator), p / "policy")
                for p in tuned]
    if not tuned:
        skipped.append(f"finetune: no policy folder under {root}/<name>/policy")
    return entries, skipped
