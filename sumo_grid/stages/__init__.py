"""The pipeline's stages; importing this package registers them in pipeline order."""

import sumo_grid.stages.ippo  # registers the stage
import sumo_grid.stages.record  # noqa: F401  (registers the stage)
from sumo_grid.stages import rollout  # noqa: F401  (registers the stage)
