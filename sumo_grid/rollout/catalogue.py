"""Every policy a run produced, found through the method records
(``sumo_grid.study.methods``) and the run layout (``sumo_grid.study.layout``), plus the
reference policies (the IPPO team of a run loads with ``policies.team.load_team``).

Each learned policy is a ``load_policy`` folder (``policy.json`` + ``policy.safetensors``)
at its method's ``folder``; the IPPO experts are one folder per learner under
``ippo/policies/`` (``learners.json`` maps agents to learners: with
``ippo.learners=group`` the agents of a preference group share one). A policy that is
absent (its method was not trained) is skipped, and ``discover`` says so;
a folder that exists but does not hold a whole policy is an ``ArtifactError`` (never a
silent skip), as is one whose ``policy.json`` does not read.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sumo_grid.integrity import ArtifactError
from sumo_grid.policies.team import LearnerMap
from sumo_grid.study.layout import RunLayout
from sumo_grid.study.methods import of_kind


@dataclass(frozen=True)
class PolicyEntry:
    """One policy to evaluate."""

    name: str
    """Its name in the results: ``random``, ``ippo/agent_0``, ``generalist``,
    ``finetune/grid`` ..."""
    kind: str
    """Its method's kind (``study.methods.KINDS``): ``reference`` (built-in), ``expert``
    (drives only ``agent``), ``generalist`` or ``finetune`` (drive every vehicle)."""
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
    from sumo_grid.policies.folder import read_meta

    meta: dict[str, Any] = read_meta(path)
    return str(meta.get("trained_in") or default)


def discover(run_dir: Path, agents: list[str], simulator: str, references: list[str],
             experts_absent: str | None = None) -> tuple[list[PolicyEntry], list[str]]:
    """The policies of ``run_dir`` in study order, and one line per policy not found.

    ``simulator`` is the run's training simulator, used where a folder's metadata does
    not name one; ``references`` are built-in policy names (random, idle, ...);
    ``experts_absent``: why the run has no IPPO experts to look for (None: look).
    """
    layout = RunLayout(run_dir)
    entries = [PolicyEntry(name, "reference", "none") for name in references]
    skipped = []
    owner = expert_folders(layout, agents)
    experts = [owner[a] for a in agents]
    if experts_absent is not None:
        skipped.append(f"ippo experts: {experts_absent}")
    elif all(is_policy_folder(p) for p in experts):
        entries += [PolicyEntry(f"ippo/{a}", "expert", trained_in(p, simulator), p, a)
                    for a, p in zip(agents, experts, strict=True)]
    else:
        missing = [str(p) for p in experts if not is_policy_folder(p)]
        skipped.append(f"ippo experts: no policy folder at {', '.join(missing)}")
    tuned = 0
    for method in of_kind("generalist", "finetune"):
        path = layout.policy(method)
        if is_policy_folder(path):
            entries.append(PolicyEntry(method.name, method.kind, trained_in(path, simulator),
                                       path))
            tuned += method.kind == "finetune"
        elif method.kind == "generalist":
            skipped.append(f"{method.name}: no policy folder at {path}")
    if not tuned:
        skipped.append(f"finetune: no policy folder under {layout.stage('finetune')}"
                       "/<name>/policy")
    return entries, skipped


def expert_folders(layout: RunLayout, agents: list[str]) -> dict[str, Path]:
    """Agent -> its IPPO learner's policy folder (``learners.json``; without it, each
    agent its own learner)."""
    learners = layout.learners_json
    owner = dict(LearnerMap.from_json(learners.read_text()).pairs) if learners.is_file() else {}
    return {a: layout.expert_policy(owner.get(a, a)) for a in agents}
