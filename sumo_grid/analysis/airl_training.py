"""AIRL's generator over its updates: the learnt reward it maximises, and its episodes.

The generator PPO learns from AIRL's reward log D - log(1 - D) = f - log pi
(``rl.airl``). Where that reward is negative on average, every step costs the generator
reward and an episode that ends early costs less: a generator that crashes sooner scores
higher on its own reward while the true return falls. This is the termination (absorbing
state) bias of adversarial imitation (Kostrikov et al. 2019, "Discriminator-Actor-Critic:
Addressing Sample Inefficiency and Reward Bias in Adversarial Imitation Learning"). This
page reads each run's AIRL training log (TensorBoard, ``baselines/airl/training/``): the
learnt reward's mean per agent-step, the generator's episode length, crash rate and
true return (mean over the agents), and how often the discriminator tells expert and
generator samples apart (a discriminator that wins drives the learnt reward down), at a
few points of its training::

    python -m sumo_grid.analysis.airl_training RUN [RUN ...] --out docs/results/airl_training.md

It needs run folders (the training logs do not travel in a bundle); the budget ladder's
``airl`` rungs (``docs/results/budget_ladder.md``) are the runs it was written for.

Where a run folder keeps AIRL's learnt reward and policy, the page also says where that
final reward ranks the recorded steps (``reward_by_state``): on the expert
demonstrations the discriminator was trained on, and on each recorded level of the same
demonstrators (the drivers at each epsilon of random actions, or IPPO's checkpoints),
each step's reward for the final generator (f - log pi with its own pi) against the
reward of an ended episode (r_A with an absorbing state, else 0). A generator whose steps
earn less than that gains by ending its episodes; and where the demonstrators' unseen
episodes earn far less than the ones the discriminator saw, the discriminator has learnt
those episodes rather than what makes them expert (it overfits).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from sumo_grid.study.layout import RunLayout

STATE_COLUMNS = ("steps", "crashed episodes", "reward per step", "median",
                 "share below ending")
"""``reward_by_state``'s figures: agent-steps, the share of agent-episodes that end in a
crash, the final generator's reward per step that does not end its episode (mean and
median), and the share of those steps that earn less than an ended episode does."""

FIGURES = {"airl/rewards/learnt_mean": "learnt reward per step",
           "episode/length": "episode length", "episode/crash_rate": "crash rate",
           "episode/return": "true return",
           "hook/airl/expert_accuracy": "D right on expert",
           "hook/airl/generator_accuracy": "D right on generator"}
"""The training log's scalars shown (the episode ones are per agent, averaged here; the
discriminator's accuracies are on its last batch of each update, ``rl.airl``)."""


def training_log(run: Path) -> pd.DataFrame:
    """Per logged update of the run's AIRL generator: its env steps and every ``FIGURES``
    scalar (episode figures averaged over the agents)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    folder = RunLayout(run).training("airl") / "tensorboard"
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no AIRL training log. Fix: name a run folder "
                                "whose baselines stage has run (a bundle has no logs)")
    events = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    events.Reload()
    tags = events.Tags().get("scalars", [])
    columns: dict[str, pd.Series] = {}
    for tag, name in FIGURES.items():
        found = [t for t in tags if t == tag or t.endswith("/" + tag)]
        if found:
            per_tag = [pd.Series({e.step: e.value for e in events.Scalars(t)}) for t in found]
            columns[name] = pd.concat(per_tag, axis=1).mean(axis=1)
    frame = pd.DataFrame(columns).sort_index()
    frame.index = frame.index.astype(int)
    frame.index.name = "env_steps"
    return frame.reset_index()


def reward_by_state(run: Path) -> tuple[pd.DataFrame, float, float] | None:
    """How the run's final AIRL reward rates recorded steps: a row for the expert
    demonstrations (the discriminator's expert data) and one per recorded level of the
    same demonstrators, with ``STATE_COLUMNS``; then the reward of an ended episode per
    step (``AirlDiscriminator.ending_reward``) and the discount. None where the run folder
    has no AIRL reward or policy."""
    from sumo_grid.data import read_recordings
    from sumo_grid.policies.folder import load_policy
    from sumo_grid.rl.airl import load_reward, transitions_from_rows

    layout = RunLayout(run)
    if not (layout.airl_reward / "reward.json").is_file() or \
            not layout.policy("airl").is_dir():
        return None
    disc, policy = load_reward(layout.airl_reward), load_policy(layout.policy("airl"))
    ending = disc.ending_reward()
    record = layout.config()["record"]
    epsilons = record.get("epsilons") if record.get("demonstrators") == "drivers" else None

    def figures(frame: pd.DataFrame) -> dict[str, float]:
        t = transitions_from_rows(frame, disc.obs_shape)
        reward = disc.generator_reward(t, policy.log_prob(t.obs, t.actions))
        living = reward[~t.ended()]
        return {"steps": len(t), "crashed episodes": float(t.ended().sum() / t.done.sum()),
                "reward per step": float(living.mean()), "median": float(np.median(living)),
                "share below ending": float((living < ending).mean())}

    rows = {"expert demonstrations (the discriminator's)":
            figures(read_recordings(layout.expert_demonstrations))}
    recordings = read_recordings(layout.recordings)
    for level, frame in recordings.groupby("checkpoint", sort=True):
        label = (f"recorded: drivers, epsilon {epsilons[int(level)]:g}" if epsilons
                 else f"recorded: IPPO update {int(level)}")
        rows[label] = figures(frame)
    table = pd.DataFrame.from_dict(rows, orient="index", columns=list(STATE_COLUMNS))
    table.index.name = "steps of"
    return table, ending, float(disc.gamma)


def state_section(table: pd.DataFrame, ending: float, gamma: float) -> list[str]:
    """The page's lines for ``reward_by_state``'s answer."""
    ended = (f"{ending:.2f} per step (r_A, so a crash step carries gamma r_A / (1 - gamma) "
             f"= {gamma * ending / (1.0 - gamma):.1f} at gamma {gamma:g})" if ending else
             "0 per step (no absorbing state)")
    return ["The final reward on recorded steps, for the final generator (f - log pi, its "
            f"own pi): an ended episode earns {ended}", "",
            table.reset_index().to_markdown(
                index=False, floatfmt=["", ".0f", ".2f", ".2f", ".2f", ".2f"]), ""]


def at_points(log: pd.DataFrame, points: int = 5) -> pd.DataFrame:
    """``points`` rows of the log spread evenly over its updates, first and last included."""
    rows = np.unique(np.linspace(0, len(log) - 1, points).round().astype(int))
    return log.iloc[rows]


def page(runs: list[Path], logs: list[pd.DataFrame], command: str,
         states: list[tuple[pd.DataFrame, float, float] | None] | None = None) -> str:
    """The markdown page: a table per run, and where ``states`` has one for the run,
    ``reward_by_state``'s answer."""
    lines = ["# AIRL's generator over its updates", "",
             f"Regenerate with: `{command}`.", "",
             "Each run's AIRL training log (`baselines/airl/training/`): the reward the "
             "generator PPO is trained on (AIRL's log D - log(1 - D) = f - log pi, mean "
             "per agent-step of each update's rollout; with an absorbing state, a crash step also "
             "carries the absorbing state's value) beside the generator's own episodes "
             "in that rollout (sampled actions; length in decisions, crash rate and the "
             "true general return, mean over the agents), and the discriminator's accuracy "
             "on expert and on generator samples (D > 0.5 on an expert sample, D < 0.5 on a "
             "generator's). A negative learnt reward makes "
             "ending an episode early pay: the termination bias of adversarial imitation "
             "(Kostrikov et al. 2019).", ""]
    for i, (run, log) in enumerate(zip(runs, logs, strict=True)):
        lines += [f"## {run.name}", "",
                  at_points(log).to_markdown(
                      index=False, floatfmt=[".0f"] + [".2f"] * (log.shape[1] - 1)), ""]
        if states and states[i] is not None:
            lines += state_section(*states[i])
    return "\n".join(lines)


def plot(runs: list[Path], logs: list[pd.DataFrame], path: Path) -> None:
    """One panel per figure against env steps, a line per run (the longest first, so a
    shorter run drawn over it stays visible where they coincide), a dotted line where
    each run ends."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sumo_grid.atomic import write_with_atomic

    names = list(FIGURES.values())
    cols = 3
    rows = -(-len(names) // cols)
    fig, grid = plt.subplots(rows, cols, figsize=(3.8 * cols, 3.2 * rows), squeeze=False)
    axes = list(grid.ravel()[:len(names)])
    for spare in grid.ravel()[len(names):]:
        spare.set_visible(False)
    order = sorted(range(len(runs)), key=lambda i: -len(logs[i]))
    for k, i in enumerate(order):
        run, log = runs[i], logs[i]
        colour = f"C{k % 10}"
        for ax, name in zip(axes, names, strict=True):
            if name in log:
                ax.plot(log["env_steps"], log[name], marker="o", ms=1.5 + k,
                        lw=1.0 + 0.8 * k, color=colour, alpha=0.85, label=run.name)
            if len(log):
                ax.axvline(log["env_steps"].iloc[-1], color=colour, ls=":", lw=0.8)
    for ax, name in zip(axes, names, strict=True):
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("generator env steps", fontsize=8)
        ax.set_xscale("log")
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    axes[0].axhline(0.0, color="k", lw=0.6)
    axes[-1].legend(fontsize=6, loc="best")
    fig.suptitle("AIRL's generator over its training", fontsize=10)
    fig.tight_layout()
    write_with_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """The command line: one ``error:`` line and exit 2 on bad input."""
    from sumo_grid.atomic import write_text_atomic

    parser = argparse.ArgumentParser(prog="python -m sumo_grid.analysis.airl_training",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders")
    parser.add_argument("--out", type=Path, required=True,
                        help="the page (its PNG beside it, same name)")
    args = parser.parse_args(argv)
    try:
        logs = [training_log(r) for r in args.runs]
        states = [reward_by_state(r) for r in args.runs]
    except (FileNotFoundError, KeyError, ValueError) as err:  # ArtifactError is one
        print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    command = "python -m sumo_grid.analysis.airl_training " + " ".join(
        [*map(str, args.runs), "--out", str(args.out)])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    png = args.out.with_suffix(".png")
    plot(args.runs, logs, png)
    write_text_atomic(args.out, page(args.runs, logs, command, states)
                      + f"\n![AIRL's generator over its training]({png.name})\n")
    print(f"airl training: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
