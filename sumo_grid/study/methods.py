"""One record per method of the study: its name in the results, the paper's label, its
kind, its policy folder in a run, the stage that trains it (and, for a baseline, the
function that does), whether it is a control of the GRID generalist, where its stage's
``metrics.json`` holds its training env steps and what demonstrations it learns from,
the prior it starts from, its fine-tuning key and the GRID paper's published figures
where the paper has them.

Everything that lists methods reads ``METHODS``: the config's defaults
(``baselines.methods``, ``generalist.controls``), the baselines stage (which trainers it
calls), the generalist stage (its controls), the evaluate stage's upstream stages and
catalogue, the fine-tuning stage, the cross-simulator report (Table 1's budget columns,
the claims) and its figures. Adding a baseline is its trainer (a function the baselines
stage calls) plus one ``register(Method(...))``.

Kinds: ``reference`` (a built-in policy), ``expert`` (the IPPO demonstrators, each
driving its own vehicle), ``generalist`` (one policy for every controlled vehicle, also
evaluated alone) and ``finetune`` (fine-tuned priors, the specialists and the Wrong
Specialist's prior; one policy for every vehicle).
"""

from __future__ import annotations

from dataclasses import dataclass, field

Figure = tuple[float, float | None]
"""A published (mean, s.e.); s.e. None where the paper gives none."""

KINDS: tuple[str, ...] = ("reference", "expert", "generalist", "finetune")
CONTROL_SOURCES: tuple[str | None, ...] = (None, "true_general", "reference_model")
"""A control's reward: none (not a control), the true general reward, a GRID model
folder fitted by the grid stage."""
DEMONSTRATIONS: tuple[str | None, ...] = (None, "recorded", "expert")
"""What a method learns from (``Method.demonstrations``)."""

PAPER_SCENARIO = "4lane_paper"
"""The scenario the paper's figures describe (highway-env, 3 controlled vehicles, 4
lanes): its columns appear only in reports of this scenario."""
PAPER_VEHICLES = 3
"""Controlled vehicles in the paper's evaluation."""
PAPER_SIMULATOR = "highway-env"
"""The simulator of the paper's experiments (the GRID paper, arXiv:2606.18537: its
figures are highway-env's), named beside its columns in every report."""


@dataclass(frozen=True)
class Method:
    """One method of the study."""

    name: str
    """Its name in the results (``results.parquet``'s ``method``/``policy``)."""
    label: str
    """The paper's name for it."""
    kind: str
    """One of ``KINDS``."""
    folder: str | None = None
    """Its policy folder under the run directory (experts: the folder of the learners'
    folders); None for a built-in."""
    stage: str | None = None
    """The stage that trains it (None for a built-in); the evaluate stage runs after
    every such stage."""
    trainer: str | None = None
    """A baseline's trainer, ``"module:function"`` (``stage="baselines"``): the function
    the baselines stage calls with the expert demonstrations
    (``stages.baselines.Demonstrations``); it writes the method's policy folder and
    returns its summary, kept under the method's name in the stage's ``metrics.json``."""
    control: str | None = None
    """A control of the GRID generalist (trained by the generalist stage on another
    reward): ``true_general`` (the true general reward itself) or ``reference_model``
    (a GRID model folder the grid stage fits, ``RunLayout.reference_model``); None: not
    a control."""
    env_steps: tuple[str, ...] | None = None
    """Where its stage's ``metrics.json`` holds its training env steps (the keys in
    order; fine-tuned methods: the steps on top of their prior). None: it learns without
    the environment (0 once its stage recorded it under its name)."""
    demonstrations: str | None = None
    """What it learns from: ``recorded`` (the record stage's episodes of every
    checkpoint, GRID's data), ``expert`` (the record stage's expert demonstrations) or
    None (none: the environment's reward only)."""
    prior: str | None = None
    """The method whose policy it starts from (None: from scratch): a fine-tuned
    method's prior, or a baseline trained after another of its stage (AIRL from BC)."""
    finetune_key: str | None = None
    """``finetune``: its name in ``finetune.policies`` and its config section."""
    published: dict[str, Figure] = field(default_factory=dict)
    """The paper's Table 1 figures (``return``, ``length``, ``entropy_bits``,
    ``held_out_abs``); empty where the paper has none."""

    @property
    def qualified_label(self) -> str:
        """The label telling a fine-tuned prior from its generalist where both appear."""
        prior = METHODS.get(self.prior or "")
        if self.kind == "finetune" and prior is not None and prior.kind == "generalist":
            return f"{self.label} (fine-tuned)"
        return self.label


METHODS: dict[str, Method] = {}
"""Every method, in the study's order (tables list methods in this order). The published
figures are the GRID paper's Table 1 (highway-env, mean ± s.e. over 50 seeds; the IPPO
experts' mean episode length from its text)."""


def register(method: Method) -> Method:
    """Add ``method`` to ``METHODS`` (a new baseline: its record); returns it."""
    if method.kind not in KINDS:
        raise ValueError(f"method {method.name}: kind {method.kind!r} is not one of {KINDS}")
    if method.control not in CONTROL_SOURCES:
        raise ValueError(f"method {method.name}: control {method.control!r} is not one of "
                         f"{CONTROL_SOURCES}")
    if method.demonstrations not in DEMONSTRATIONS:
        raise ValueError(f"method {method.name}: demonstrations {method.demonstrations!r} "
                         f"is not one of {DEMONSTRATIONS}")
    if method.trainer is not None and ":" not in method.trainer:
        raise ValueError(f"method {method.name}: trainer {method.trainer!r} is not "
                         "'module:function'")
    METHODS[method.name] = method
    return method


def unregister(name: str) -> None:
    """Remove a method (tests that add a toy one take it away again)."""
    METHODS.pop(name, None)


def label(name: str, qualified: bool = False) -> str:
    """The paper's name of a method (the name itself when it has no record);
    ``qualified``: ``GRID (fine-tuned)`` where generalist and fine-tuned share a table."""
    method = METHODS.get(name)
    if method is None:
        return name
    return method.qualified_label if qualified else method.label


def rank(name: str) -> int:
    """Sort key: the study's order, names without a record last."""
    order = list(METHODS)
    return order.index(name) if name in order else len(order)


def of_kind(*kinds: str) -> list[Method]:
    """The methods of the given kinds, in study order."""
    return [m for m in METHODS.values() if m.kind in kinds]


def trained_by(stage: str) -> list[Method]:
    """The methods the stage ``stage`` trains, in study order."""
    return [m for m in METHODS.values() if m.stage == stage]


def training_stages() -> tuple[str, ...]:
    """Every stage that trains a method (the evaluate stage's upstream stages), in the
    order of first appearance in ``METHODS``."""
    return tuple(dict.fromkeys(m.stage for m in METHODS.values() if m.stage))


def controls(source: str | None = None) -> list[Method]:
    """The GRID generalist's controls (``source``: only those of that ``control``)."""
    return [m for m in METHODS.values()
            if m.control is not None and (source is None or m.control == source)]


def generalist_methods() -> list[str]:
    """The generalist stage's learners: the GRID generalist, then its controls."""
    return ["generalist", *(m.name for m in controls())]


def finetuned_from(prior: str) -> Method | None:
    """The fine-tuned method whose prior is ``prior`` (None if there is none)."""
    return next((m for m in of_kind("finetune") if m.prior == prior), None)


def by_finetune_key(key: str) -> Method:
    """The fine-tuned method named ``key`` in ``finetune.policies``; ``KeyError`` naming
    the valid keys."""
    for m in of_kind("finetune"):
        if m.finetune_key == key:
            return m
    valid = ", ".join(m.finetune_key for m in of_kind("finetune") if m.finetune_key)
    raise KeyError(f"unknown fine-tuning policy {key!r}; choose from {valid}")


def finetune_label(key: str) -> str:
    """The label of a fine-tuned method named by its ``finetune.policies`` key (the key
    itself when no record has it)."""
    try:
        return by_finetune_key(key).label
    except KeyError:
        return key


BC_TRAINER = "sumo_grid.stages.baselines:train_bc"
AIRL_TRAINER = "sumo_grid.stages.baselines:train_airl"
TRAINING = ("training", "env_steps")
"""Where a PPO-trained method's summary holds its env steps."""

for _method in (
    Method("ippo", "IPPO experts", "expert", "ippo/policies", stage="ippo",
           env_steps=TRAINING, published={"length": (33.0, None)}),
    Method("generalist", "GRID", "generalist", "generalist/policy", stage="generalist",
           env_steps=TRAINING, demonstrations="recorded",
           published={"return": (34.7, 0.8), "length": (37.9, 0.8),
                      "entropy_bits": (1.98, None)}),
    Method("bc", "BC", "generalist", "baselines/bc/policy", stage="baselines",
           trainer=BC_TRAINER, demonstrations="expert",
           published={"return": (29.8, 1.8), "length": (31.7, 1.7),
                      "entropy_bits": (1.93, None)}),
    Method("airl", "AIRL", "generalist", "baselines/airl/policy", stage="baselines",
           trainer=AIRL_TRAINER, prior="bc", env_steps=("airl", *TRAINING),
           demonstrations="expert",
           published={"return": (28.8, 1.8), "length": (30.4, 1.7),
                      "entropy_bits": (1.89, None)}),
    # Controls of the GRID generalist (same stage, PPO settings, budget, seed and env),
    # each on another reward mapped onto the same range: the truth, its (s, a) fit, and
    # one (s, a) fit of R_p without agent identity (GRID without disentangling).
    Method("oracle", "Oracle (true general reward)", "generalist", "generalist/oracle/policy",
           stage="generalist", control="true_general",
           env_steps=("controls", "oracle", *TRAINING)),
    Method("ceiling", "Ceiling ((s, a) fit of the true general reward)", "generalist",
           "generalist/ceiling/policy", stage="generalist", control="reference_model",
           env_steps=("controls", "ceiling", *TRAINING), demonstrations="recorded"),
    Method("pooled", "Pooled (one (s, a) fit of R_p)", "generalist", "generalist/pooled/policy",
           stage="generalist", control="reference_model",
           env_steps=("controls", "pooled", *TRAINING), demonstrations="recorded"),
    Method("finetune/grid", "GRID", "finetune", "finetune/grid/policy", stage="finetune",
           prior="generalist", finetune_key="grid",
           env_steps=("policies", "grid", "env_steps"),
           published={"return": (34.9, 1.0), "length": (37.9, 1.0),
                      "held_out_abs": (0.349, 0.025)}),
    Method("finetune/bc", "BC", "finetune", "finetune/bc/policy", stage="finetune",
           prior="bc", finetune_key="bc", env_steps=("policies", "bc", "env_steps"),
           published={"return": (29.9, 1.8), "length": (32.0, 1.7),
                      "held_out_abs": (0.272, 0.032)}),
    Method("finetune/airl", "AIRL", "finetune", "finetune/airl/policy", stage="finetune",
           prior="airl", finetune_key="airl", env_steps=("policies", "airl", "env_steps"),
           published={"return": (24.3, 2.0), "length": (26.0, 1.9),
                      "held_out_abs": (0.188, 0.028)}),
    Method("finetune/right", "Right Specialist", "finetune", "finetune/right/policy",
           stage="finetune", finetune_key="right",
           env_steps=("policies", "right", "env_steps"),
           published={"return": (22.1, 1.7), "length": (23.7, 1.7),
                      "held_out_abs": (0.232, 0.029)}),
    Method("finetune/wrong", "Wrong Specialist", "finetune", "finetune/wrong/policy",
           stage="finetune", prior="finetune/wrong_prior", finetune_key="wrong",
           env_steps=("policies", "wrong", "env_steps"),
           published={"return": (34.0, 1.6), "length": (34.9, 1.5),
                      "held_out_abs": (0.302, 0.031)}),
    # The Wrong Specialist's prior: an IPPO expert on the wrong lane, or trained by the
    # finetune stage when none passes the expert bar (then it has a folder of its own).
    Method("finetune/wrong_prior", "wrong-lane expert (the Wrong Specialist's prior)",
           "finetune", "finetune/wrong_prior/policy", stage="finetune",
           env_steps=("wrong_prior", *TRAINING)),
    Method("random", "random", "reference"),
    Method("idle", "idle", "reference"),
    Method("crawler", "crawler (lowest target speed, no lane change)", "reference"),
    Method("careful", "careful lane keeper", "reference"),
    Method("overtaking", "overtaker", "reference"),
):
    register(_method)
