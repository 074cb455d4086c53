"""Training success by block of training episodes, beside the test and cross-play results.

With both sides learning, a success rate that falls during training could be pursuers
that got worse or an evader that got better. The cross-play games (`learn.crossplay`:
each learned side against the fixed `rule` and `random` opponents on the test episodes)
tell them apart, so this table puts them side by side, per panel (setting, scenario,
team), pooled over the panel's cells (its x values) and seeds:

- success per tenth of the training episodes (100 at the paper's protocol): the share
  of episodes that ended before `max_steps`. In a walled arena an episode ends early
  only when every evader is caught, so that is the success rate; with exits an evader
  that leaves also ends it early, so settings with exits get no block columns;
- the test success of learned against learned;
- the four cross-play success rates, where the rows hold them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .reward_curves import BLOCKS, blocks

PAIRINGS = ("learned-vs-rule", "rule-vs-learned", "learned-vs-random", "random-vs-learned")
"""Cross-play pairings, pursuers first (`learn.crossplay`)."""


def _walled(row: dict) -> bool:
    return row["run"]["env"].get("boundary", "exit") == "wall"


def block_success(row: dict) -> np.ndarray | None:
    """Per tenth of the run's training episodes, the share that ended before max_steps
    (None where the arena has exits or the row holds no episode lengths)."""
    lengths = row.get("train", {}).get("length")
    if not lengths or not _walled(row) or len(lengths) < BLOCKS:
        return None
    return blocks(np.asarray(lengths) < int(row["run"]["env"]["max_steps"]))


def training_blocks(pts, experiments: Sequence[str] | None = None) -> list[dict]:
    """One line per (experiment, setting, scenario, team): block success, test success and
    cross-play success, each the mean over the panel's runs."""
    groups: dict[tuple, list] = {}
    for p in pts:
        if experiments is None or p.experiment in experiments:
            groups.setdefault((p.experiment, p.setting, p.scenario, p.team), []).append(p)
    out = []
    for (experiment, setting, scenario, team), items in sorted(groups.items()):
        rows = [r for p in items for r in p.rows]
        per_run = [b for b in (block_success(r) for r in rows) if b is not None]
        line = {
            "experiment": experiment,
            "setting": setting,
            "scenario": scenario,
            "team": f"{team[0]}P/{team[1]}E",
            "runs": len(rows),
            "blocks": None if len(per_run) < len(rows) else np.mean(per_run, 0).round(3).tolist(),
            "test": round(float(np.mean([r["test"]["success_rate"] for r in rows])), 3),
        }
        for key in PAIRINGS:
            values = [r.get("crossplay", {}).get(key, {}).get("success_rate") for r in rows]
            line[key] = None if any(v is None for v in values) else round(float(np.mean(values)), 3)
        out.append(line)
    return out


def markdown(lines: Sequence[dict]) -> str:
    """The table as Markdown; '-' where a value does not exist."""
    out = [
        "# Training success by block, test and cross-play",
        "",
        "Per panel, pooled over its cells and seeds (rules in `analysis/blocks.py`). Blocks: "
        "the share of training episodes that ended before `max_steps`, per tenth of "
        "training (walled arenas only). Test: learned pursuers against the learned evader. "
        "Cross-play: pursuers first, on the same test episodes.",
        "",
    ]
    head = ["experiment", "setting", "scenario", "team", "runs"]
    head += [f"b{i + 1}" for i in range(BLOCKS)] + ["test", *PAIRINGS]
    out.append("| " + " | ".join(head) + " |")
    out.append("|---|---|---:|---|" + "---:|" * (len(head) - 4))
    for line in lines:
        cells = [line["experiment"], line["setting"], str(line["scenario"]), line["team"]]
        cells.append(str(line["runs"]))
        blocks = line["blocks"] or [None] * BLOCKS
        for v in [*blocks, line["test"], *(line[k] for k in PAIRINGS)]:
            cells.append("-" if v is None else f"{v:.2f}")
        out.append("| " + " | ".join(cells) + " |")
    out.append("")
    return "\n".join(out)
