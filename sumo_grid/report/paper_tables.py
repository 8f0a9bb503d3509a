"""The paper's tables from pooled runs: Table 1 (the methods with their training budget,
then the reference drivers), the lane occupancy table and the fine-tuning table, with the
paper's figures beside ours where the paper describes the scenario. Each returns
(display, numbers): the markdown cells and the figures behind them."""

from __future__ import annotations

from typing import Any

import pandas as pd

from sumo_grid.envs.common import to_highway_lane
from sumo_grid.report.runs import Run, home, modes_in, stage_metrics, team_size
from sumo_grid.report.statistics import estimate
from sumo_grid.rollout.metrics import format_pm as cell
from sumo_grid.study import methods
from sumo_grid.study.methods import METHODS, Method


def paper_columns(scenario, vehicles: int) -> bool:
    """Whether the paper's published figures describe this table: its scenario with its
    number of controlled vehicles."""
    return scenario.name == methods.PAPER_SCENARIO and vehicles == methods.PAPER_VEHICLES


def vehicles_text(n: int) -> str:
    """``1 vehicle`` or ``N vehicles``."""
    return "1 vehicle" if n == 1 else f"{n} vehicles"


def paper_note(scenario, vehicles: int) -> str:
    """Where the paper's columns come from, or why there are none."""
    if paper_columns(scenario, vehicles):
        return f"; paper: {methods.PAPER_SIMULATOR}"
    return (f"; no paper columns: the paper describes {methods.PAPER_SCENARIO} with "
            f"{methods.PAPER_VEHICLES} vehicles")


def paper_lane(scenario) -> str:
    """The held-out lane in paper numbering, with its SUMO number ('-': none)."""
    held = scenario.held_out_lane
    return "-" if held is None else f"{to_highway_lane(held, scenario.lanes)} (SUMO lane {held})"


def table1_rows() -> list[tuple[Method | None, Method | None]]:
    """Table 1's rows: (generalist, the method fine-tuned from it), each generalist with
    its fine-tuned counterpart (either may be None), then the specialists."""
    rows: list[tuple[Method | None, Method | None]] = []
    for gen in methods.of_kind("generalist"):
        rows.append((gen, methods.finetuned_from(gen.name)))
    paired = {t.name for _, t in rows if t is not None}
    rows += [(None, t) for t in methods.of_kind("finetune")
             if t.finetune_key and t.name not in paired]
    return rows


def _dig(d: Any, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def training_budget(run: Run) -> dict[str, dict[str, int | None]]:
    """Per method: training env steps (PPO steps in the environment; fine-tuned methods:
    the fine-tuning steps on top of their prior) and demonstrations (episodes it learns
    from: ``recorded``, the record stage's episodes of every checkpoint, or ``expert``,
    its expert demonstrations), each where its ``study.methods`` record says its stage's
    ``metrics.json`` holds it. A method whose stage did not record a figure gets None."""
    rec = stage_metrics(run, "record")
    demos = {"recorded": (len(rec.get("rows_per_checkpoint", {}))
                          * int(rec["episodes_per_checkpoint"])
                          if "episodes_per_checkpoint" in rec else None),
             "expert": _dig(rec, "expert", "episodes"), None: 0}
    out = {}
    for m in METHODS.values():
        if m.stage is None:
            continue
        metrics = stage_metrics(run, m.stage)
        steps = (_dig(metrics, *m.env_steps) if m.env_steps is not None
                 else 0 if metrics.get(m.name) is not None else None)
        count = demos[m.demonstrations]
        out[m.name] = {"env_steps": None if steps is None else int(steps),
                       "demonstrations": None if count is None else int(count)}
    return out


def budget_cell(runs: list[Run], method: str, key: str) -> tuple[str, int | None]:
    """A method's training figure over ``runs``: the value (the same in every run of one
    study) or ``low-high`` where runs differ; '-' where none recorded it."""
    values = sorted({v for r in runs if (v := training_budget(r).get(method, {}).get(key))
                     is not None})
    if not values:
        return "-", None
    return (str(values[0]) if len(values) == 1 else f"{values[0]}-{values[-1]}"), values[-1]


TABLE1_FIGURES: tuple[tuple[str, str, int], ...] = (
    ("return", "return", 1), ("length", "length", 1), ("crash_rate", "crash rate", 2),
    ("mean_speed", "speed (m/s)", 1))


def table1(frame: pd.DataFrame, sim: str, scenario, vehicles: int,
           runs: list[Run] | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The paper's Table 1 in ``sim``, one row per method and evaluation mode (the modes
    side by side): generalists (return, length, crash rate, speed, entropy, training env
    steps and demonstrations) with their fine-tuned counterparts (return, length,
    held-out-lane absolute, fine-tuning env steps), then the reference drivers (return,
    length, crash rate, speed; they ignore the mode: one row). Ours beside the paper's
    where the paper describes this scenario. Returns (display, numbers)."""
    data = home(frame, sim, vehicles)
    runs = [r for r in (runs or []) if r.simulator == sim]
    with_paper = paper_columns(scenario, vehicles)
    rows, numbers = [], []
    for gen, tuned in table1_rows():
        for mode in modes_in(data):
            here = data[data["mode"] == mode]
            g = here[here["policy"] == gen.name] if gen else here.iloc[:0]
            t = here[here["policy"] == tuned.name] if tuned else here.iloc[:0]
            if not len(g) and not len(t):
                continue
            pg = gen.published if gen else {}
            pt = tuned.published if tuned else {}
            label = (tuned or gen).label
            num = {"method": label, "mode": mode, "simulator": sim, "vehicles": vehicles}
            disp = {"method": label, "mode": mode}
            for fig, name, digits in TABLE1_FIGURES:
                e = estimate(g, fig, scenario)
                disp[name] = e.cell(digits)
                num |= e.as_dict(f"generalist_{fig}")
                if with_paper and fig in ("return", "length"):
                    disp[f"{name} (paper)"] = cell(*pg.get(fig, (None, None)), digits)
                    num |= {f"paper_generalist_{fig}": pg.get(fig, (None, None))[0]}
            e = estimate(g, "entropy_bits", scenario)
            disp["entropy (bits)"] = e.cell(2)
            num |= e.as_dict("generalist_entropy_bits")
            if with_paper:
                pe = pg.get("entropy_bits", (None, None))[0]
                disp["entropy (paper)"] = cell(pe, None, 2)
                num |= {"paper_generalist_entropy_bits": pe}
            for key, title in (("env_steps", "env steps"), ("demonstrations", "demos")):
                shown, value = budget_cell(runs, gen.name, key) if gen else ("-", None)
                disp[title] = shown
                num[f"generalist_{key}"] = value
            for fig, name, digits in (("return", "fine-tuned return", 1),
                                      ("length", "fine-tuned length", 1),
                                      ("held_out_abs", "fine-tuned held-out lane abs", 3)):
                e = estimate(t, fig, scenario)
                disp[name] = e.cell(digits)
                num |= e.as_dict(f"fine-tuned_{fig}")
                if with_paper:
                    disp[f"{name} (paper)"] = cell(*pt.get(fig, (None, None)), digits)
                    num |= {f"paper_fine-tuned_{fig}": pt.get(fig, (None, None))[0]}
            shown, value = budget_cell(runs, tuned.name, "env_steps") if tuned else ("-", None)
            disp["fine-tuning env steps"] = shown
            num["fine-tuned_env_steps"] = value
            rows.append(disp)
            numbers.append(num)
    for ref in reference_methods(data):
        g = data[data["method"] == ref]
        first = modes_in(g)[:1]
        g = g[g["mode"].isin(first)]  # the references' rows are shared by every mode
        disp = {"method": methods.label(ref), "mode": "any (built-in)"}
        num = {"method": methods.label(ref), "mode": "any", "simulator": sim,
               "vehicles": vehicles}
        for fig, name, digits in TABLE1_FIGURES:
            e = estimate(g, fig, scenario)
            disp[name] = e.cell(digits)
            num |= e.as_dict(f"generalist_{fig}")
        disp |= {"env steps": "0", "demos": "0"}
        rows.append(disp)
        numbers.append(num)
    display = pd.DataFrame(rows)
    return display.fillna("-") if len(display) else display, pd.DataFrame(numbers)


def reference_methods(frame: pd.DataFrame) -> list[str]:
    """The built-in references of a frame, in study order then by name."""
    refs = set(frame.loc[frame["trained_in"] == "none", "method"]) if len(frame) else set()
    return sorted(refs, key=lambda m: (methods.rank(m), m))


def lane_methods(frame: pd.DataFrame) -> list[str]:
    """The methods of the lane table: experts, generalists and references in study order,
    then references without a record."""
    named = [m.name for m in METHODS.values() if m.kind in ("expert", "generalist",
                                                            "reference")]
    refs = frame.loc[frame["trained_in"] == "none", "method"] if len(frame) else []
    return named + sorted(set(refs) - set(named))


def lane_table(frame: pd.DataFrame, sim: str, scenario) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Lane occupancy of the generalists, the experts and the references in ``sim``
    (home-trained), per mode (the references, which ignore it, once), with the run's
    team and alone: pooled per step within a run (averaged over runs where there are
    several), paper numbering in the display
    (lane 0 = leftmost), both numberings, labelled, in the numbers."""
    lanes = scenario.lanes
    full = team_size(frame)
    rows, numbers = [], []
    for method in lane_methods(frame):
        for vehicles in dict.fromkeys((full, 1)):
            data = home(frame, sim, vehicles)
            data = data[data["method"] == method]
            builtin = bool(len(data)) and (data["trained_in"] == "none").all()
            for mode in modes_in(data)[:1] if builtin else modes_in(data):
                here = data[data["mode"] == mode]
                if not len(here):
                    continue
                if builtin:  # the references' rows are shared by every mode
                    mode = "any (built-in)"
                occ = [estimate(here, f"occupancy_paper_{k}", scenario).mean for k in range(lanes)]
                ent = estimate(here, "entropy_bits", scenario)
                row = {"method": methods.label(method), "vehicles": vehicles, "mode": mode,
                       **{f"paper lane {k}": cell(occ[k], None, 2) for k in range(lanes)},
                       "entropy (bits)": ent.cell(2)}
                if paper_columns(scenario, full):
                    published = METHODS[method].published if method in METHODS else {}
                    row["paper entropy"] = cell(published.get("entropy_bits", (None,))[0],
                                                None, 2)
                rows.append(row)
                numbers.append({"method": method, "simulator": sim, "vehicles": vehicles,
                                "mode": mode,
                                **{f"paper_lane_{k}": occ[k] for k in range(lanes)},
                                **{f"sumo_lane_{k}": occ[to_highway_lane(k, lanes)]
                                   for k in range(lanes)},
                                **ent.as_dict("entropy_bits"),
                                "vehicle_episodes": len(here)})
    return pd.DataFrame(rows), pd.DataFrame(numbers)


def finetune_table(frame: pd.DataFrame, sim: str, scenario
                   ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The fine-tuned policies in ``sim`` with the run's team, per mode: return, length,
    crash rate, held-out-lane absolute occupancy, with the paper's where it describes
    them."""
    vehicles = team_size(frame)
    data = home(frame, sim, vehicles)
    with_paper = paper_columns(scenario, vehicles)
    rows, numbers = [], []
    for method in methods.of_kind("finetune"):
        if not method.finetune_key:
            continue
        mine = data[data["policy"] == method.name]
        for mode in modes_in(mine):
            here = mine[mine["mode"] == mode]
            pub = method.published if with_paper else {}
            disp = {"method": method.label, "mode": mode}
            num = {"method": method.name, "simulator": sim, "mode": mode}
            for fig, digits in (("return", 1), ("length", 1), ("crash_rate", 2),
                                ("held_out_abs", 3)):
                e = estimate(here, fig, scenario)
                disp[fig.replace("_", " ")] = e.cell(digits)
                num |= e.as_dict(fig)
                if fig in pub:
                    disp[f"{fig.replace('_', ' ')} (paper)"] = cell(*pub[fig], digits)
                    num |= {f"paper_{fig}": pub[fig][0], f"paper_{fig}_se": pub[fig][1]}
            rows.append(disp)
            numbers.append(num)
    return pd.DataFrame(rows), pd.DataFrame(numbers)
