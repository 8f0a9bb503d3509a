"""IPPO training throughput (simulation plus learning) against the SUMO env's own decision
rate, with the environments placed in different ways, and IPPO in the highway twin,
measured in one run on one machine.

    python benchmarks/ippo_throughput.py [--repeats 3] [--updates 4] [--n-steps 512]
                                         [--simulator both|sumo|highway]
                                         [--highway-n-steps 64] [--env-decisions 2000]
                                         [--configs "2 workers,1 worker"]

All on 4lane with 3 agents, at the default budget's settings (``budget=default``: learning
rate, obs_scale, training reward) with ``n_steps`` decisions per environment per update:

- ``env``: the SUMO env alone in this process, random meta-actions (no policy), one seeded
  reset and then unseeded resets at episode ends, as training does: lockstep decisions/s;
- ``2 workers``: IPPO with two worker processes (the default on 2 cores);
- ``1 worker``: IPPO with one worker process;
- ``inline + 1 worker``: two environments, the learner stepping one itself while a worker
  steps the other (``EnvPool(inline=True)``);
- ``inline``: one environment stepped by the learner itself (no IPC at all);
- ``... overlap``: the same placement with ``ippo.overlap=true`` (the next rollout is
  collected while a learner thread learns from the last one);
- ``4 workers``: four environments on however many cores there are (on 2 cores each
  policy pass then serves twice the env steps; an update holds twice the samples);
- ``highway 2 workers``: IPPO in the twin with two workers (``--highway-n-steps``: it is
  slower), and the twin env alone (``highway env``).

An env step is one lockstep decision of one environment (all its live agents act). Each
configuration's rate counts the updates after the first (which carries one-off costs);
CPU-seconds per env step add the learner's process time to its workers' (``/proc``).
The configurations are interleaved ``--repeats`` times, so that a load that comes and goes
shifts them alike; printed are the median and the spread (min-max) over the repeats of
each rate and of each ratio to the env rate of the same repeat, the load average before
and after, and where an IPPO update's time went (median over repeats of the per-update
means): policy forward passes (``policy``), the slowest worker's own ``env.step``
(``env_compute``), the rest of the lockstep step's wall time (``ipc``: messages and
waiting for the slowest worker), resets, bookkeeping and the PPO epochs (``learn``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

SUMO_CONFIGS = {"2 workers": (2, False, False), "1 worker": (1, False, False),
                "inline + 1 worker": (2, True, False), "inline": (1, True, False),
                "2 workers overlap": (2, False, True), "1 worker overlap": (1, False, True),
                "inline + 1 worker overlap": (2, True, True), "4 workers": (4, False, False),
                "4 workers overlap": (4, False, True)}
"""Name -> (environments, the learner steps environment 0 itself, ``ippo.overlap``)."""


def default_run(simulator: str, updates: int, n_steps: int, n_envs: int,
                overlap: bool = False):
    """The run config of ``budget=default`` on 4lane, IPPO resized for a benchmark."""
    from sumo_grid.run import compose

    return compose(["scenario=4lane", "budget=default", f"simulator={simulator}",
                    f"ippo.updates={updates}", f"ippo.n_steps={n_steps}",
                    f"ippo.n_envs={n_envs}", "ippo.checkpoints=[]",
                    f"ippo.overlap={str(overlap).lower()}"])


def cpu_seconds(pid: int) -> float:
    """User plus system CPU seconds of process ``pid`` so far (Linux ``/proc``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def env_rate(simulator: str, decisions: int) -> dict[str, float]:
    """Lockstep decisions/s and CPU-seconds per decision of one env in this process,
    random actions, unseeded resets at episode ends."""
    import numpy as np

    from sumo_grid.envs import make_env

    env = make_env("4lane", simulator=simulator)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(decisions):
        env.step({a: int(rng.integers(5)) for a in env.agents})
        if not env.agents:
            env.reset()
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    env.close()
    return {"rate": decisions / seconds, "cpu_per_step": cpu / decisions}


class _Clock:
    """An identity relabelling hook (the update is exactly the one without a hook) whose
    ``after_update`` notes the wall time and the CPU time of the learner and workers."""

    def __init__(self, pids: list[int]) -> None:
        self.pids, self.marks = pids, []

    def __call__(self, _name, batch):
        return batch.rewards

    def after_update(self, *_args) -> None:
        self.marks.append((time.perf_counter(),
                           time.process_time() + sum(cpu_seconds(p) for p in self.pids)))


def ippo_rate(simulator: str, updates: int, n_steps: int, n_envs: int,
              inline: bool = False, overlap: bool = False) -> dict:
    """Train a fresh IPPO population: env steps/s and CPU-seconds per env step over the
    updates after the first, and the mean time breakdown per update. Overlapped, update k
    collects rollout k + 1 and the last update collects nothing, so the rate counts the
    updates after the first and before the last (each one rollout and one PPO update)."""
    from sumo_grid.envs.pool import EnvPool
    from sumo_grid.rl.training import train
    from sumo_grid.rollout.evaluation import env_spec

    run = default_run(simulator, updates, n_steps, n_envs, overlap)
    spec = env_spec(run, run.ippo.duration)
    extra = {"inline": True} if inline else {}  # so that the two worker rows run on main too
    with tempfile.TemporaryDirectory() as tmp, EnvPool(spec, n_envs, **extra) as pool:
        clock = _Clock(pool.pids)
        out = train(run.ippo, pool, Path(tmp), seed=0, key=simulator, relabel=clock,
                    progress=False, log=lambda _: None)
    marks = clock.marks[:-1] if overlap else clock.marks
    if len(marks) < 2:
        raise SystemExit(f"error: --updates {updates} leaves no update to time; "
                         f"use --updates {4 if overlap else 3} or more")
    (w0, c0), (w1, c1) = marks[0], marks[-1]
    steps = (len(marks) - 1) * n_steps * n_envs
    return {"rate": steps / (w1 - w0), "cpu_per_step": (c1 - c0) / steps, "summary": out}


def _line(name: str, rates: list[float], cpus: list[float], ratios: list[float] | None
          ) -> str:
    med = statistics.median
    text = (f"{name:22s} {med(rates):7.1f} steps/s [{min(rates):6.1f}-{max(rates):6.1f}]  "
            f"{1000 * med(cpus):6.2f} ms CPU/step")
    if ratios is not None:
        text += f"  / env {med(ratios):5.2f} [{min(ratios):.2f}-{max(ratios):.2f}]"
    return text


def main() -> None:
    """Measure and print every rate, the ratios, the CPU cost and the time breakdown."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--simulator", choices=("both", "sumo", "highway"), default="both")
    parser.add_argument("--n-steps", type=int, default=512,
                        help="lockstep decisions per environment per update (SUMO)")
    parser.add_argument("--highway-n-steps", type=int, default=64,
                        help="the same for the twin (it is slower)")
    parser.add_argument("--updates", type=int, default=4,
                        help="updates per configuration; the first is not counted")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--env-decisions", type=int, default=2000)
    parser.add_argument("--configs", default="2 workers,2 workers overlap,"
                                             "inline + 1 worker,inline + 1 worker overlap",
                        help="the SUMO IPPO configurations to run, comma-separated "
                             "(``2 workers,1 worker`` runs on a pool without ``inline``)")
    args = parser.parse_args()
    configs = {name: SUMO_CONFIGS[name] for name in args.configs.split(",")}
    load0 = os.getloadavg()
    print(f"4lane, {args.updates} updates x {args.n_steps} steps per environment (the "
          f"first update not counted), {args.repeats} repeats interleaved, budget=default "
          f"settings otherwise; {os.cpu_count()} cores; load average before "
          f"{load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    results: dict[str, list[dict]] = {}
    for _ in range(args.repeats):
        plan = []
        if args.simulator in ("both", "sumo"):
            plan.append(("env", lambda: env_rate("sumo", args.env_decisions)))
            plan += [(name, lambda n=n, i=i, o=o: ippo_rate("sumo", args.updates,
                                                             args.n_steps, n, i, o))
                     for name, (n, i, o) in configs.items()]
        if args.simulator in ("both", "highway"):
            plan.append(("highway env", lambda: env_rate("highway",
                                                         max(50, args.env_decisions // 20))))
            plan.append(("highway 2 workers", lambda: ippo_rate(
                "highway", args.updates, args.highway_n_steps, 2)))
        for name, fn in plan:
            results.setdefault(name, []).append(fn())
    load1 = os.getloadavg()
    print("rate: median [min-max] over repeats; CPU: learner + workers per env step; "
          "/ env: ratio to the env rate of the same repeat and simulator")
    for name, runs in results.items():
        base = "highway env" if name.startswith("highway") else "env"
        ratios = None if name == base else [r["rate"] / e["rate"] for r, e in
                                            zip(runs, results[base], strict=True)]
        print(_line(name, [r["rate"] for r in runs], [r["cpu_per_step"] for r in runs],
                    ratios))
    print(f"load average after {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    for name, runs in results.items():
        if "summary" not in runs[0]:
            continue
        keys = ("time/policy", "time/env_compute", "time/ipc", "time/reset",
                "time/bookkeeping", "time/learn")
        overlapped = "time/learn_wait" in runs[0]["summary"]["time_per_update"]
        if overlapped:  # the learning runs beside the collection: only its wait adds
            keys = (*keys[:-1], "time/learn_wait")
        per = []
        for r in runs:
            t = r["summary"]["time_per_update"]
            total = t["time/collect"] + t["time/learn_wait" if overlapped else "time/learn"]
            per.append(t | {"time/ipc": t["time/env"] - t["time/env_compute"],
                            "total": total})
        total = statistics.median(p["total"] for p in per)
        parts = ", ".join(f"{k.split('/')[1]} {statistics.median(p[k] for p in per):.2f} s "
                          f"({100 * statistics.median(p[k] / p['total'] for p in per):.0f}%)"
                          for k in keys)
        beside = (f"; learn {statistics.median(p['time/learn'] for p in per):.2f} s in the "
                  "learner thread beside the collection") if overlapped else ""
        print(f"per update, {name}: {total:.2f} s = {parts}{beside}")


if __name__ == "__main__":
    main()
