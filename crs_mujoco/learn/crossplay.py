"""Cross-play: what each learned side learned, against fixed opponents.

With both sides learning, a success rate that falls cannot by itself tell weaker
pursuers from a stronger evader. After a Trainer's test phase, `crossplay` plays each
learned side, frozen, against the fixed `rule` and `random` policies of the other side,
on the same test episodes (the runs' test seeds: the same start positions):

| key                   | pursuers            | evaders             |
|-----------------------|---------------------|---------------------|
| `learned-vs-rule`     | the learned ones    | the greedy rule     |
| `rule-vs-learned`     | the greedy rule     | the learned ones    |
| `learned-vs-random`   | the learned ones    | uniform random      |
| `random-vs-learned`   | uniform random      | the learned ones    |

A key whose learned side did not learn in the run (a fixed policy there) is left out.
Where a pairing is the run's own test (e.g. learned pursuers trained against the rule
evader), its test episodes are reused: they are the same games.
"""

from __future__ import annotations

import dataclasses

from crs_mujoco.game.metrics import summarize
from crs_mujoco.learn.run import LEARNED
from crs_mujoco.learn.trainer import Trainer

PAIRINGS = {
    "learned-vs-rule": ("learned", "rule"),
    "rule-vs-learned": ("rule", "learned"),
    "learned-vs-random": ("learned", "random"),
    "random-vs-learned": ("random", "learned"),
}
"""Cross-play key -> (pursuers, evaders): 'learned' is the run's learned side."""
METRICS = ("success_rate", "success_ci95", "mean_steps", "mean_steps_ci95")
"""What each cross-play entry holds (the metrics of docs/rules.md: Metrics)."""


def metrics_of(records: list[dict]) -> dict:
    """The cross-play entry of a run's games: "episodes" and METRICS."""
    summary = summarize(
        [r["success"] for r in records],
        [r["steps"] for r in records],
        [r["evader_exit"] for r in records],
    )
    return {"episodes": summary["episodes"], **{k: summary[k] for k in METRICS}}


def _tests(trainer: Trainer) -> list[list[dict]]:
    """Each run's test records."""
    tests: list[list[dict]] = [[] for _ in range(trainer.K)]
    for r in trainer.records:
        if r["phase"] == "test":
            tests[r["run"]].append(r)
    return tests


def crossplay_records(trainer: Trainer) -> dict[str, list[list[dict]]]:
    """The cross-play games of a finished `trainer`: {key: each run's test records}, for
    the keys of PAIRINGS that apply (see the module docstring)."""
    if not trainer.finished():
        raise ValueError("crossplay needs a trainer that has finished its test phase")
    run = trainer.run
    trained = {"pursuer": run.pursuer_policy, "evader": run.evader_policy}
    out: dict[str, list[list[dict]]] = {}
    for key, (p, e) in PAIRINGS.items():
        wanted = {"pursuer": p, "evader": e}
        learned = [side for side, who in wanted.items() if who == "learned"]
        if any(trained[side] not in LEARNED for side in learned):
            continue  # that side did not learn in these runs
        policies = {
            side: trained[side] if who == "learned" else who for side, who in wanted.items()
        }
        if policies == trained:
            out[key] = _tests(trainer)  # the run's own test: the same games
        else:
            cells = [
                dataclasses.replace(
                    cell,
                    pursuer_policy=policies["pursuer"],
                    evader_policy=policies["evader"],
                    train_episodes=0,
                    frozen=("pursuer", "evader"),
                )
                for cell in trainer.cells
            ]
            pairing = Trainer(cells)
            for side in learned:
                pairing.sides[side].learner.load_policy_state(
                    trainer.sides[side].learner.policy_state()
                )
            while pairing.advance():
                pass
            out[key] = _tests(pairing)
    return out


def crossplay(trainer: Trainer) -> tuple[list[dict[str, dict]], dict[str, dict]]:
    """Cross-play metrics of a finished `trainer`: (per run, in the trainer's run order,
    {key: metrics}; and {key: metrics} over every run's games), each metrics dict holding
    "episodes" and METRICS."""
    games = crossplay_records(trainer)
    per_run: list[dict[str, dict]] = [{} for _ in range(trainer.K)]
    pooled = {}
    for key, runs in games.items():
        for k, records in enumerate(runs):
            per_run[k][key] = metrics_of(records)
        pooled[key] = metrics_of([r for records in runs for r in records])
    return per_run, pooled
