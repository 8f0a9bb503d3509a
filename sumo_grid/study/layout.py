"""The run folder's layout: every path the stages, the catalogue and the report read or
write under ``out=DIR``, in one object (the run folder is the bus between stages).

    DIR/run.json                         the resolved config, scenario and provenance
    DIR/<stage>/metrics.json, timing.json, fingerprint
    DIR/ippo/policies/<learner>/         the IPPO experts (learners.json maps agents)
    DIR/grid/model/                      the fitted GRID model
    DIR/grid/references/{ceiling,pooled}/  its (s, a) references, as GRID model folders
    DIR/grid/references/oracle.json      the true general reward's range map (oracle)
    DIR/record/, DIR/record/expert/      recordings, expert demonstrations
    DIR/<method folder>/                 each method's policy folder (``study.methods``)
    DIR/generalist/training/             the GRID generalist's training (resume, logs)
    DIR/generalist/<control>/{policy,training}/  the oracle, ceiling and pooled controls
    DIR/baselines/airl/reward/           AIRL's learnt reward
    DIR/finetune/curves.csv              fine-tuning curves
    DIR/evaluate/results.parquet         every policy in both simulators
    DIR/report/                          the run's report
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sumo_grid.study import methods
from sumo_grid.study.methods import METHODS, Method


def reference_models() -> tuple[str, ...]:
    """GRID's (s, a) references the grid stage saves as model folders: the controls whose
    reward is one (``study.methods``, ``control="reference_model"``)."""
    return tuple(m.name for m in methods.controls("reference_model"))


STAGE_ORDER: tuple[str, ...] = ("rollout", "ippo", "record", "grid", "generalist", "baselines",
                                "finetune", "evaluate")
"""The run's stage folders in pipeline order: a cheap baseline, the demonstrators and
their recordings, GRID and its generalist, the BC/AIRL baselines, fine-tuning, then every
policy evaluated in both simulators."""


def stage_rank(name: str) -> int:
    """Sort key of a stage folder: pipeline order, unknown names last."""
    return STAGE_ORDER.index(name) if name in STAGE_ORDER else len(STAGE_ORDER)


@dataclass(frozen=True)
class RunLayout:
    """The paths of one run folder (nothing is created or read here)."""

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    @property
    def run_json(self) -> Path:
        """The run's record (``run.json``)."""
        return self.root / "run.json"

    def config(self) -> dict:
        """The configuration the run was composed with (``run.json``'s ``config``)."""
        import json

        return json.loads(self.run_json.read_text())["config"]

    @property
    def population_csv(self) -> Path:
        """Every controlled vehicle's preferences, one row each (``population.csv``)."""
        return self.root / "population.csv"

    def stage(self, name: str) -> Path:
        """A stage's folder."""
        return self.root / name

    def metrics(self, stage: str) -> Path:
        """A stage's ``metrics.json``."""
        return self.stage(stage) / "metrics.json"

    def timing(self, stage: str) -> Path:
        """A stage's ``timing.json``."""
        return self.stage(stage) / "timing.json"

    def fingerprint(self, stage: str) -> Path:
        """A stage's fingerprint file."""
        return self.stage(stage) / "fingerprint"

    def upstream(self, stage: str) -> Path:
        """The fingerprints a stage's upstream folders held when it ran (``upstream.json``)."""
        return self.stage(stage) / "upstream.json"

    @property
    def lock(self) -> Path:
        """The run's lock file, held by the one process writing the folder."""
        return self.root / "run.lock"

    def timings(self) -> list[Path]:
        """Every stage's ``timing.json`` that exists, sorted."""
        return sorted(self.root.glob("*/timing.json"))

    # ippo
    @property
    def learners_json(self) -> Path:
        """Agent -> learner mapping of the IPPO population."""
        return self.stage("ippo") / "learners.json"

    def expert_policy(self, learner: str) -> Path:
        """One IPPO learner's policy folder."""
        return self.root / METHODS["ippo"].folder / learner

    # grid and record
    @property
    def grid_model(self) -> Path:
        """The fitted GRID model."""
        return self.stage("grid") / "model"

    def reference_model(self, name: str) -> Path:
        """One of GRID's (s, a) references, saved as a GRID model folder: ``ceiling`` (R_g's
        network fitted to the true general reward) or ``pooled`` (fitted to R_p without
        agent identity)."""
        if name not in reference_models():
            raise ValueError(f"no reference model {name!r}; there are {reference_models()}")
        return self.stage("grid") / "references" / name

    @property
    def oracle_reward(self) -> Path:
        """The true general reward's range map (``grid.true_general``), the oracle's reward."""
        return self.stage("grid") / "references" / "oracle.json"

    @property
    def recordings(self) -> Path:
        """The record stage's recordings."""
        return self.stage("record")

    @property
    def expert_demonstrations(self) -> Path:
        """The expert demonstrations (``record.expert_episodes``)."""
        return self.stage("record") / "expert"

    # methods
    def policy(self, method: str | Method) -> Path:
        """A method's policy folder (``study.methods``)."""
        record = METHODS[method] if isinstance(method, str) else method
        if record.folder is None:
            raise ValueError(f"method {record.name} is built in; it has no policy folder")
        return self.root / record.folder

    def method_dir(self, method: str | Method) -> Path:
        """The folder holding a method's policy folder and its training."""
        return self.policy(method).parent

    def training(self, method: str | Method) -> Path:
        """A PPO-trained method's training folder (resume, TensorBoard, ``updates.csv``)."""
        return self.method_dir(method) / "training"

    @property
    def airl_reward(self) -> Path:
        """AIRL's learnt reward."""
        return self.stage("baselines") / "airl" / "reward"

    @property
    def finetune_curves(self) -> Path:
        """The fine-tuning curves."""
        return self.stage("finetune") / "curves.csv"

    # evaluate and report
    @property
    def results(self) -> Path:
        """Every policy's vehicle-episodes in both simulators."""
        return self.stage("evaluate") / "results.parquet"

    @property
    def report(self) -> Path:
        """The run's own report folder."""
        return self.root / "report"

    def relative(self, path: Path) -> str:
        """``path`` relative to the run folder, as the metrics files name it."""
        return Path(path).relative_to(self.root).as_posix()
