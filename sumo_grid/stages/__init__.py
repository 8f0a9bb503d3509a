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
from sumo_grid.study.layout import STAGE_ORDER

# The study, in the run layout's order (independent of import order; stages not
# registered yet are passed over).
STUDY = STAGE_ORDER
order_stages(STUDY)
