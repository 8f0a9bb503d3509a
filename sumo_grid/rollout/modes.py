"""Evaluation modes (``evaluate.modes``): how a learned policy picks its action when it is
scored. Here, apart from the evaluation recipe (``rollout.evaluation``), so the command
line's check of a config reads them without importing pandas and scipy."""

from __future__ import annotations

from typing import Any

from omegaconf import OmegaConf

MODES: tuple[str, ...] = ("greedy", "sampled")
"""Evaluation modes: ``greedy`` takes each learned policy's most likely action (argmax),
``sampled`` draws it from the policy's distribution."""


def eval_modes(cfg: Any) -> list[str]:
    """The evaluate stage's modes (``evaluate.modes``, default both), in ``MODES`` order;
    ``ValueError`` naming the remedy for an empty list, an unknown or a repeated mode."""
    modes = OmegaConf.select(cfg, "evaluate.modes", default=None)
    modes = list(MODES) if modes is None else [str(m) for m in modes]
    unknown = [m for m in modes if m not in MODES]
    if not modes or unknown or len(set(modes)) != len(modes):
        got = ", ".join(modes) or "none"
        raise ValueError(f"evaluate.modes=[{got}]: name each of {', '.join(MODES)} at most "
                         f"once, at least one. Fix: evaluate.modes=[{','.join(MODES)}]")
    return [m for m in MODES if m in modes]


def is_greedy(mode: str) -> bool:
    """Whether ``mode`` takes the most likely action (the runner's ``deterministic``)."""
    return mode == "greedy"


def eval_deterministic(cfg: Any) -> bool:
    """The stages' own evaluations (curves, checks): sampled unless ``evaluate.modes``
    leaves ``sampled`` out (then greedy)."""
    return "sampled" not in eval_modes(cfg)
