"""The `crs-mujoco` command line.

`crs-mujoco rollout`: play fixed policies (the greedy rule or uniform random) of both
sides on a config and print the SPEC metrics; `--out DIR` writes `config.json`,
`episodes.csv` and `summary.json` there.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from crs_mujoco.config import EnvConfig


def parse_set(pairs: list[str]) -> dict[str, Any]:
    """`field=value` overrides of EnvConfig, values parsed as JSON where possible."""
    fields = {f.name for f in dataclasses.fields(EnvConfig)}
    out: dict[str, Any] = {}
    for pair in pairs:
        if "=" not in pair:
            raise SystemExit(f"--set expects field=value; got {pair!r}")
        key, raw = pair.split("=", 1)
        if key not in fields:
            raise SystemExit(f"--set: {key!r} is not an EnvConfig field; fields: {sorted(fields)}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out[key] = tuple(value) if isinstance(value, list) else value
    return out


def _git_revision() -> str | None:
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def provenance() -> dict[str, Any]:
    """Package versions, python and git revision, for self-describing output folders."""
    from importlib.metadata import PackageNotFoundError, version

    versions = {}
    for name in ("crs-mujoco", "mujoco", "dm-control", "numpy", "pettingzoo", "gymnasium"):
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    return {
        "versions": versions,
        "python": platform.python_version(),
        "git_revision": _git_revision(),
    }


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON via a temporary file and rename, so a killed run leaves no half file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)


def write_csv_atomic(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


def format_summary(summary: dict) -> str:
    lo, hi = summary["success_ci95"]
    slo, shi = summary["mean_steps_ci95"]
    elo, ehi = summary["exit_ci95"]
    return (
        f"episodes      {summary['episodes']}\n"
        f"success rate  {summary['success_rate']:.3f}  (95% CI {lo:.3f}-{hi:.3f})\n"
        f"mean steps    {summary['mean_steps']:.1f}  (95% CI {slo:.1f}-{shi:.1f})\n"
        f"exit rate     {summary['exit_rate']:.3f}  (95% CI {elo:.3f}-{ehi:.3f})"
    )


def cmd_rollout(args: argparse.Namespace) -> Path | None:
    from crs_mujoco.rollout import fixed_policy, play

    try:
        config = EnvConfig(**parse_set(args.set))
        pursuer = fixed_policy(args.pursuer_policy, "pursuer")
        evader = fixed_policy(args.evader_policy, "evader")
    except (TypeError, ValueError) as err:
        raise SystemExit(f"error: {err}") from None
    records, summary = play(
        config, pursuer, evader, args.episodes, args.num_envs, args.seed, progress=not args.quiet
    )
    print(
        f"{args.pursuer_policy} pursuers vs {args.evader_policy} evaders, "
        f"{config.n_pursuers}P/{config.n_evaders}E, boundary={config.boundary}, "
        f"masks={config.pursuer_mask}/{config.evader_mask}, seed={args.seed}"
    )
    print(format_summary(summary))
    if args.out is None:
        return None
    out = Path(args.out)
    meta = {
        "config": config.to_dict(),
        "seed": args.seed,
        "pursuer_policy": args.pursuer_policy,
        "evader_policy": args.evader_policy,
        "episodes": args.episodes,
        "num_envs": args.num_envs,
        **provenance(),
    }
    write_json_atomic(out / "config.json", meta)
    write_csv_atomic(out / "episodes.csv", records)
    write_json_atomic(out / "summary.json", summary)
    print(f"wrote {out}/config.json, episodes.csv, summary.json")
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="crs-mujoco", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    ro = sub.add_parser("rollout", help="play fixed policies and print the SPEC metrics")
    ro.add_argument("--episodes", type=int, default=300, help="episodes to play (default 300)")
    ro.add_argument("--num-envs", type=int, default=64, help="envs stepped together (default 64)")
    ro.add_argument("--seed", type=int, default=0, help="seed of the start-position streams")
    ro.add_argument("--pursuer-policy", default="rule", help="'rule' (greedy, default) or 'random'")
    ro.add_argument("--evader-policy", default="rule", help="'rule' (greedy, default) or 'random'")
    ro.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override an EnvConfig field, e.g. --set boundary=wall (repeatable)",
    )
    ro.add_argument(
        "--out", default=None, help="folder for config.json, episodes.csv, summary.json"
    )
    ro.add_argument("--quiet", action="store_true", help="no progress bar")
    ro.set_defaults(func=cmd_rollout)
    return parser


def main(argv: list[str] | None = None) -> Path | None:
    args = build_parser().parse_args(argv)
    if args.command == "rollout" and args.episodes < 1:
        raise SystemExit(f"error: --episodes={args.episodes} must be >= 1")
    return args.func(args)


def console_main() -> int:
    """Entry point of the `crs-mujoco` console script (exit status 0 on success)."""
    main(sys.argv[1:])
    return 0


if __name__ == "__main__":
    console_main()
