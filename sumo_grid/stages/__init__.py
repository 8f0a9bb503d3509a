"""The pipeline's stages; importing this package registers them and fixes their order."""

from sumo_grid.pipeline import order_stages
from sumo_grid.stages import ippo, record, rollout  # noqa: F401  (each registers its stage)

# Pipeline order, independent of import order: a cheap baseline first, then the population.
order_stages(("rollout", "ippo", "record"))
