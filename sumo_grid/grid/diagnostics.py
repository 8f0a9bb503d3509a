"""How well a fitted GRID model recovers the known split of the recorded driving reward.

The recordings carry the ground truth next to R_p: ``general_reward`` (speed, collision
and headway terms) and ``specific_reward`` (the agent's lane preference). Every function
here takes a fitted model (a ``FittedGrid``, a ``GeneralReward``, a bare ``GridModel`` or
a saved model folder) and recorded rows (a ``GridDataset`` from ``from_recordings`` or a
recordings folder), so a model fitted on one simulator's recordings can be scored on the
other's (``score_general``).

Figures (all on the rows given, normally held-out episodes):

- ``pearson_general``: raw R_g against the true general reward.
- ``pearson_reconstruction``: R_g + R_s against R_p.
- ``pearson_specific``: R_s against the true specific reward, pooled over agents, and
  per agent (None where that agent's specific reward is constant on the rows).
- ``lane_bias``: per lane, mean(R_g - true general) over the rows in that lane; the spread
  (max - min over lanes) divided by the standard deviation of the true general reward.
  R_g's constant offset cancels; a lane bonus that stayed in R_g does not.
- ``collision_gap``: mean R_g on crash rows minus mean R_g elsewhere (negative when the
  collision penalty was learnt), and the same for the truth.
- ``collision_gap_matched``: the same gap at the same speed: rows binned by the speed
  before their step (``speed_before``; a crash row's recorded speed is the one after the
  crash) into bands of ``SPEED_BAND`` m/s, in each band mean R_g at crash rows minus
  mean R_g at the other rows, averaged over the bands that have both, weighted by
  their crash rows. Crashes happen at other speeds than ordinary driving, so the raw gap
  mixes R_g's speed term into its collision term; an (s, a) model that only learnt
  speed shows a raw gap but no matched one. ``collision_gap_matched_truth``: the truth's.
- ``pearson_speed``: R_g against the speed before the step at the rows that did not
  crash (positive when R_g rewards speed).
- ``headway_gap``: on rows that did not crash, mean R_g where the headway component is
  paid (``rc_headway`` > 0: following closer than ``min_headway``) minus mean R_g
  elsewhere (negative when the headway penalty was learnt), and the same for the truth.
- the embeddings' spread by preference: ``grid.spread``; the PNG figures:
  ``grid.plots``.
- ``state_overlap``: per checkpoint, the share of rows whose (lane, speed, leader gap,
  action) cell is visited by at least two agents.
- ``route_figures`` (networks with a choice of route, per agent with a preferred route):
  where the route preference went. On the rows past the split (not crashed), the gap
  mean(on the preferred branch) - mean(on the other branch) of R_s and of R_g, each beside
  the same gap of its ground truth, and R_s against the unweighted route component.
  Route preference in R_s and not in R_g: the R_s gap near the true specific gap, the R_g
  gap near the true general gap (speed differences between the branches, not the route).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
import torch

from sumo_grid.data.schema import RECORDED_EPISODE_KEYS
from sumo_grid.envs.common import HeadwayReader
from sumo_grid.grid.dataset import GridDataset
from sumo_grid.grid.inputs import ModelLike, RowsLike, as_model, as_rows
from sumo_grid.grid.spread import embedding_spread

SPEED_BIN = 2.0
"""Width in m/s of the speed cells of ``state_overlap``."""
GAP_BIN = 10.0
"""Width in metres of the leader-gap cells of ``state_overlap`` (no leader: its own cell)."""


@torch.no_grad()
def decompose(model: ModelLike, data: GridDataset, chunk: int = 8192) -> dict[str, np.ndarray]:
    """R_g and, for a GRID model with this data's agents, R_s, in reward units, per row."""
    net = as_model(model).eval()
    dev = net.target_mean.device
    general, specific = [], []
    with_specific = net.n_agents == data.n_agents and net.n_agents > 1
    for lo in range(0, len(data), chunk):
        s = torch.from_numpy(data.s[lo:lo + chunk]).to(dev)
        a = None if data.a is None else torch.from_numpy(data.a[lo:lo + chunk]).to(dev)
        g = net.general_reward(s, a)
        if with_specific:
            p = torch.from_numpy(data.p[lo:lo + chunk]).to(dev)
            sp = net.specific_reward(s, a, net.embeddings[p])
        else:
            sp = torch.zeros_like(g)
        g, sp = net.to_reward_units(g, sp)
        general.append(g.cpu().double().numpy())
        specific.append(sp.cpu().double().numpy())
    out = {"general": np.concatenate(general)}
    if with_specific:
        out["specific"] = np.concatenate(specific)
    return out


# --- figures --------------------------------------------------------------------------

def pearson(x: np.ndarray, y: np.ndarray) -> float | None:
    """Pearson r, or None where either side is constant (r undefined)."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if len(x) < 2 or x.std() == 0 or y.std() == 0:
        return None
    return float(np.corrcoef(x, y)[0, 1])


def lane_bias(general: np.ndarray, truth: np.ndarray, lane: np.ndarray) -> dict[str, Any]:
    """Spread over lanes of mean(R_g - truth), over the std of the truth; and per lane."""
    err = pd.Series(np.asarray(general) - np.asarray(truth)).groupby(np.asarray(lane)).mean()
    spread = float(err.max() - err.min()) if len(err) > 1 else 0.0
    scale = float(np.std(truth))
    return {"lane_bias": spread / scale if scale > 0 else None,
            "by_lane": {int(k): float(v - err.mean()) for k, v in err.items()}}


def collision_gap(values: np.ndarray, crashed: np.ndarray) -> float | None:
    """mean(values on crash rows) - mean(values elsewhere); None without both kinds."""
    crashed = np.asarray(crashed, bool)
    if crashed.all() or not crashed.any():
        return None
    return float(np.mean(values[crashed]) - np.mean(values[~crashed]))


SPEED_BAND = 2.0
"""Width in m/s of the speed bands of ``collision_gap_matched``."""


def collision_gap_matched(values: np.ndarray, crashed: np.ndarray, speed: np.ndarray,
                          band: float = SPEED_BAND) -> float | None:
    """Speed-matched collision response: per speed band (``band`` m/s wide), mean(values
    at crash rows) - mean(values at the other rows), averaged over the bands with both
    kinds of row, weighted by each band's crash rows (rows without a speed left out);
    None where no band has both."""
    values = np.asarray(values, np.float64)
    crashed = np.asarray(crashed, bool)
    bands = np.floor(np.asarray(speed, np.float64) / band)
    frame = pd.DataFrame({"v": values, "crash": crashed, "band": bands}).dropna()
    means = frame.groupby(["band", "crash"])["v"].mean().unstack()
    counts = frame[frame["crash"]].groupby("band").size()
    if True not in means or False not in means:
        return None
    both = means.dropna()
    if both.empty:
        return None
    weights = counts.reindex(both.index).to_numpy(float)
    gaps = (both[True] - both[False]).to_numpy(float)
    return float(np.sum(weights * gaps) / weights.sum())


def speed_before(rows: pd.DataFrame) -> np.ndarray:
    """Each row's speed BEFORE its step: the previous row's ``speed`` (recorded after the
    step) in the same vehicle-episode; NaN on a first step. A crash row's own speed is
    what the simulator reports after the crash (SUMO: 0, the car removed), not the speed
    it crashed at."""
    keys = [k for k in RECORDED_EPISODE_KEYS if k in rows]
    order = rows.sort_values([*keys, "t"], kind="stable")
    before = order.groupby(keys, sort=False)["speed"].shift(1)
    return before.reindex(rows.index).to_numpy(np.float64)


def leader_m(data: GridDataset) -> np.ndarray:
    """Metres to the leader, front to front (``common.HeadwayReader.leader_m``, the one
    leader gap), from each row's observation (NaN: none perceived), read with the
    recorded scenario's observation layout."""
    from sumo_grid.scenario import load_scenario  # only for the observation's layout

    scenario = load_scenario(str(data.rows["scenario"].iloc[0]))
    obs_cfg = scenario.observation
    features = list(obs_cfg.features)
    if not set(HeadwayReader.GAP_FEATURES) <= set(features):
        return np.full(len(data), np.nan)
    obs = data.s.reshape(len(data), obs_cfg.vehicles, len(features)).astype(np.float64)
    dx = HeadwayReader(scenario, HeadwayReader.GAP_FEATURES).leader_m(obs)
    return np.where(np.isfinite(dx), dx, np.nan)


def state_overlap(data: GridDataset) -> dict[int, float]:
    """Per checkpoint: share of rows in (lane, speed, leader-gap, action) cells that at
    least two agents visit (cells of ``SPEED_BIN`` m/s and ``GAP_BIN`` m)."""
    rows = as_rows(data).rows
    gap = leader_m(data)
    cells = pd.DataFrame({
        "checkpoint": rows["checkpoint"].to_numpy(), "p": data.p, "lane": rows["lane"],
        "speed": np.floor(rows["speed"].to_numpy() / SPEED_BIN),
        "gap": np.where(np.isnan(gap), -1, np.floor(np.nan_to_num(gap) / GAP_BIN)),
        "action": -1 if data.a is None else data.a})
    keys = ["checkpoint", "lane", "speed", "gap", "action"]
    agents = cells.groupby(keys)["p"].transform("nunique")
    shared = (agents >= 2).groupby(cells["checkpoint"]).mean()
    return {int(k): float(v) for k, v in shared.items()}


def route_figures(general: np.ndarray, specific: np.ndarray, data: GridDataset
                  ) -> dict[str, dict[str, float | None]]:
    """Per agent with a preferred route: where its route preference went (module
    docstring). Agents without one, and recordings without route columns, give nothing."""
    rows = data.rows
    if "route" not in rows or not (rows["preferred_route"] != "").any():
        return {}
    truth_g = rows["general_reward"].to_numpy(np.float64)
    truth_s = rows["specific_reward"].to_numpy(np.float64)
    route = rows["route"].to_numpy(str)
    preferred = rows["preferred_route"].to_numpy(str)
    component = rows["rc_route_preference"].to_numpy(np.float64)
    road = ~rows["crashed"].to_numpy(bool)

    def gap(values: np.ndarray, on: np.ndarray, off: np.ndarray) -> float | None:
        return float(values[on].mean() - values[off].mean()) if on.any() and off.any() \
            else None

    out = {}
    for p, name in enumerate(data.agents or range(data.n_agents)):
        mine = (data.p == p) & road
        if not mine.any() or preferred[mine][0] == "":
            continue
        past = mine & (route != "")
        on, off = past & (route == preferred), past & (route != preferred)
        out[str(name)] = {
            "preferred_route": str(preferred[mine][0]),
            "rows_on": int(on.sum()), "rows_off": int(off.sum()),
            "route_gap_specific": gap(specific, on, off),
            "route_gap_specific_truth": gap(truth_s, on, off),
            "route_gap_general": gap(general, on, off),
            "route_gap_general_truth": gap(truth_g, on, off),
            "pearson_route_specific": pearson(specific[mine], component[mine]),
        }
    return out


def score_general(reward_or_model: ModelLike, recordings: RowsLike,
                  checkpoints: list[int] | None = None) -> dict[str, Any]:
    """R_g of a fitted model on any recorded rows (any simulator): pearson_general,
    collision_gap, collision_gap_matched and headway_gap (with the truth's),
    pearson_speed, lane_bias, rows. The cross-simulator score."""
    data = as_rows(recordings, checkpoints)
    rows = data.rows
    general = decompose(reward_or_model, data)["general"]
    truth = rows["general_reward"].to_numpy(np.float64)
    crashed = rows["crashed"].to_numpy(bool)
    speed = speed_before(rows)
    seen = ~crashed & np.isfinite(speed)
    close = rows["rc_headway"].to_numpy(np.float64) > 0
    return {
        "pearson_general": pearson(general, truth),
        "collision_gap": collision_gap(general, crashed),
        "collision_gap_truth": collision_gap(truth, crashed),
        "collision_gap_matched": collision_gap_matched(general, crashed, speed),
        "pearson_speed": pearson(general[seen], speed[seen]),
        **truth_response(data),
        "headway_gap": collision_gap(general[~crashed], close[~crashed]),
        "headway_gap_truth": collision_gap(truth[~crashed], close[~crashed]),
        "lane_bias": lane_bias(general, truth, rows["lane"].to_numpy())["lane_bias"],
        "rows": len(data),
        "simulators": sorted(set(rows["simulator"])),
    }


def truth_response(recordings: RowsLike) -> dict[str, float | None]:
    """The true general reward's own speed and collision response on recorded rows
    (``pearson_speed_truth``, ``collision_gap_matched_truth``): what R_g's figures are read
    against. A reward with a headway term can fall with speed even where it pays speed."""
    rows = as_rows(recordings).rows
    truth = rows["general_reward"].to_numpy(np.float64)
    crashed = rows["crashed"].to_numpy(bool)
    speed = speed_before(rows)
    seen = ~crashed & np.isfinite(speed)
    return {"pearson_speed_truth": pearson(truth[seen], speed[seen]),
            "collision_gap_matched_truth": collision_gap_matched(truth, crashed, speed)}


def diagnose(fitted: ModelLike, data: GridDataset) -> dict[str, Any]:
    """Every figure of one GRID fit on ``data``'s rows (see the module docstring)."""
    data = as_rows(data)
    rows = data.rows
    parts = decompose(fitted, data)
    if "specific" not in parts:
        raise ValueError("diagnose needs a GRID model fitted on these agents (R_s)")
    general, specific = parts["general"], parts["specific"]
    truth_g = rows["general_reward"].to_numpy(np.float64)
    truth_s = rows["specific_reward"].to_numpy(np.float64)
    per_agent = {}
    for p, name in enumerate(data.agents or range(data.n_agents)):
        mine = data.p == p
        per_agent[str(name)] = pearson(specific[mine], truth_s[mine])
    bias = lane_bias(general, truth_g, rows["lane"].to_numpy())
    return {
        **score_general(fitted, data),
        "pearson_reconstruction": pearson(general + specific, data.r),
        "pearson_specific": pearson(specific, truth_s),
        "per_agent": per_agent,
        "lane_bias_by_lane": bias["by_lane"],
        "general_offset": float(np.mean(general - truth_g)),
        "embedding_spread": {k: v for k, v in embedding_spread(fitted, data).items()
                             if k not in ("groups", "embeddings")},
        "per_agent_route": route_figures(general, specific, data),
    }
