"""The GRID paper's published evaluation figures (its Table 1: highway-env, mean ± s.e.
over 50 seeds), shown beside ours in every table that has a counterpart."""

from __future__ import annotations

GENERALIST: dict[str, dict[str, tuple[float, float | None]]] = {
    "generalist": {"return": (34.7, 0.8), "length": (37.9, 0.8), "entropy_bits": (1.98, None)},
    "bc": {"return": (29.8, 1.8), "length": (31.7, 1.7), "entropy_bits": (1.93, None)},
    "airl": {"return": (28.8, 1.8), "length": (30.4, 1.7), "entropy_bits": (1.89, None)},
}
"""Generalists: return, episode length, lane-occupancy entropy (bits, no s.e. published)."""

FINETUNED: dict[str, dict[str, tuple[float, float | None]]] = {
    "finetune/grid": {"return": (34.9, 1.0), "length": (37.9, 1.0),
                      "held_out_abs": (0.349, 0.025)},
    "finetune/bc": {"return": (29.9, 1.8), "length": (32.0, 1.7), "held_out_abs": (0.272, 0.032)},
    "finetune/airl": {"return": (24.3, 2.0), "length": (26.0, 1.9),
                      "held_out_abs": (0.188, 0.028)},
    "finetune/right": {"return": (22.1, 1.7), "length": (23.7, 1.7),
                       "held_out_abs": (0.232, 0.029)},
    "finetune/wrong": {"return": (34.0, 1.6), "length": (34.9, 1.5),
                       "held_out_abs": (0.302, 0.031)},
}
"""Fine-tuned priors and the specialists: return, length, held-out-lane ("Lane-3")
absolute occupancy."""

IPPO_MEAN_LENGTH = 33.0
"""The paper's IPPO experts average 33.0 steps per episode."""

SIMULATOR = "highway"
"""The paper evaluated in highway-env only."""

LABELS: dict[str, str] = {
    "generalist": "GRID", "bc": "BC", "airl": "AIRL", "ippo": "IPPO experts",
    "finetune/grid": "GRID", "finetune/bc": "BC", "finetune/airl": "AIRL",
    "finetune/right": "Right Specialist", "finetune/wrong": "Wrong Specialist",
    "finetune/wrong_specialist": "wrong-lane expert (the Wrong Specialist's prior)",
    "random": "random", "idle": "idle"}
"""Method names as the paper prints them."""

ORDER: tuple[str, ...] = ("ippo", "generalist", "bc", "airl", "finetune/grid", "finetune/bc",
                          "finetune/airl", "finetune/right", "finetune/wrong",
                          "finetune/wrong_specialist", "random", "idle")
"""The order methods are listed in (the study's)."""


def label(name: str, qualified: bool = False) -> str:
    """The paper's name of a method; ``qualified`` tells fine-tuned priors from their
    generalists (``GRID (fine-tuned)``) where both appear in one table."""
    text = LABELS.get(name, name)
    if qualified and name in ("finetune/grid", "finetune/bc", "finetune/airl"):
        text += " (fine-tuned)"
    return text


def rank(name: str) -> int:
    """Sort key: the study's order, unknown names last."""
    return ORDER.index(name) if name in ORDER else len(ORDER)
