"""The recording schema: one row per agent-step, the same columns in every shard.

Bump ``SCHEMA_VERSION`` whenever a column changes meaning or type; the version is stored
in every shard's Parquet metadata (``sumo_grid.schema_version``) and in the manifest.
Version 2 added the route columns (``preferred_route``, ``route``, ``on_preferred_route``);
shards of version 1 are read with them filled in as ``ADDED`` says (no preferred route, no
split passed: what every version-1 scenario, on a straight road, recorded).
Version 3 added the headway reward component (``rc_headway``, a general component): older
recordings are refused (``OLDEST_READABLE``), since their general reward is not the one
the scenarios now define; record them again.

Columns (in file order):

==================  =========  ====================================================
run_id              string     the training run the policies come from
simulator           string     ``sumo`` or ``highway``
scenario            string     scenario name
checkpoint          int32      learner updates behind the acting policy (0 = initial)
seed                int64      ``reset(seed=...)`` of the episode
episode             int32      episode index within its checkpoint
t                   int32      decision index within the episode, from 0
agent               string     agent name
p                   int32      agent index (GRID's p)
obs                 list<f32>  observation the action was chosen from, flattened row-major
action              int32      meta-action (0 left, 1 idle, 2 right, 3 faster, 4 slower)
reward              float64    the agent's reward R_p for this step
general_reward      float64    its general part (ground truth)
specific_reward     float64    its specific part; general + specific == reward
rc_<component>      float64    each reward component, unweighted
lane                int32      lane after the step (scenario numbering, 0 = rightmost)
preferred_lane      int32      the agent's preferred lane (-1: none)
preferred_route     string     the branch the agent prefers at the split ("": none)
route               string     the branch taken at the split ("": not passed yet, or a
                               network without a split)
on_preferred_route  bool       ``route`` is the preferred one (what ``rc_route_preference``
                               pays)
speed               float64    speed after the step (m/s)
crashed             bool       the agent crashed in this step
terminated          bool       the episode ended for the agent (crash)
truncated           bool       the episode was cut (time limit, left the road)
==================  =========  ====================================================
"""

from __future__ import annotations

import pyarrow as pa

from sumo_grid.envs.common import REWARD_COMPONENTS

SCHEMA_VERSION = 3
OLDEST_READABLE = 3
"""Recordings of an older schema version are refused: version 3 changed the reward."""
METADATA_PREFIX = "sumo_grid."
ADDED: dict[int, dict[str, object]] = {
    2: {"preferred_route": "", "route": "", "on_preferred_route": False},
}
"""Columns each schema version added, with the value that rows of older shards read as."""
EPISODE_KEYS: tuple[str, ...] = ("seed", "episode", "agent")
"""The columns that name one vehicle-episode among one policy's episodes (what
``rollout.metrics`` groups a rollout's rows by)."""
RECORDED_EPISODE_KEYS: tuple[str, ...] = ("run_id", "checkpoint", *EPISODE_KEYS)
"""The columns that name one vehicle-episode of the recordings, which hold the episodes
of many policies: the run and checkpoint of the policy, then ``EPISODE_KEYS``."""


def arrow_schema(metadata: dict[str, str] | None = None,
                 components: tuple[str, ...] = REWARD_COMPONENTS) -> pa.Schema:
    """The Arrow schema of a shard, with ``metadata`` (keys prefixed ``sumo_grid.``): one
    ``rc_<name>`` column per reward component (``scenario.model.REWARD_TABLE``)."""
    fields = [
        ("run_id", pa.string()), ("simulator", pa.string()), ("scenario", pa.string()),
        ("checkpoint", pa.int32()), ("seed", pa.int64()), ("episode", pa.int32()),
        ("t", pa.int32()), ("agent", pa.string()), ("p", pa.int32()),
        ("obs", pa.list_(pa.float32())), ("action", pa.int32()), ("reward", pa.float64()),
        ("general_reward", pa.float64()), ("specific_reward", pa.float64()),
        *[(f"rc_{k}", pa.float64()) for k in components],
        ("lane", pa.int32()), ("preferred_lane", pa.int32()),
        ("preferred_route", pa.string()), ("route", pa.string()),
        ("on_preferred_route", pa.bool_()), ("speed", pa.float64()),
        ("crashed", pa.bool_()), ("terminated", pa.bool_()), ("truncated", pa.bool_()),
    ]
    meta = {f"{METADATA_PREFIX}schema_version": str(SCHEMA_VERSION)}
    meta |= {f"{METADATA_PREFIX}{k}": str(v) for k, v in (metadata or {}).items()}
    return pa.schema(fields, metadata=meta)


def columns() -> list[str]:
    """Column names of a shard, in file order."""
    return arrow_schema().names
