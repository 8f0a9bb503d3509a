"""The pipeline's stages; importing this package registers them and fixes their order."""

from sumo_grid.pipeline import order_stages
from sumo_grid.stages import (  # noqa: F401  (each registers its stage)
    baselines,
    evaluate,
    finetune,
    generalist,
    grid,
    ippo,
    record,
    rollout,
)

# The study, in order: a cheap baseline, the demonstrators and their recordings, GRID and
# its generalist, the BC/AIRL baselines, fine-tuning, then every policy evaluated in both
# simulators. Independent of import order; stages not registered yet are passed over.
STUDY = ("rollout", "ippo", "record", "grid", "generalist", "baselines", "finetune",
         "evaluate")
order_stages(STUDY)
