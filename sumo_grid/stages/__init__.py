"""The pipeline's stages; importing this package registers them in pipeline order."""

from sumo_grid.stages import rollout  # noqa: F401  (registers the stage)
