"""`crs-mujoco train`, `eval` and `rollout`: training runs, their evaluation, fixed policies.

- `train --preset NAME_OR_PATH [--set field=value ...] --out DIR`: train and test
  CRS-DQN runs (one per seed, batched), or runs of BenchMARL's algorithms
  (`--pursuer-policy mappo`, in `.venv-benchmarl`); a rerun into the same DIR resumes.
- `eval --run DIR`: test a trained run, or fixed policies on its config.
- `rollout`: play fixed policies (the greedy rule or uniform random) of both sides on a
  config and print the metrics.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from crs_mujoco.experiments import presets
from crs_mujoco.files import format_summary, provenance, read_json, writable_folder
from crs_mujoco.game.config import EnvConfig


def _dynamics(config) -> str:
    """', physical (obstacles=...)' for a physical config, '' in grid mode."""
    if not config.physical:
        return ""
    return f", dynamics=physical, obstacles={config.obstacles}"


def out_folder(value: str | None, option: str = "--out") -> Path | None:
    """The folder an `--out` option names (None when not given), checked before any work:
    an empty value (which would write into the current folder) and a path that cannot be
    written are a ValueError naming the option."""
    if value is None:
        return None
    if not value.strip():
        raise ValueError(f"{option} {value!r} is empty: expected a folder path")
    return writable_folder(Path(value), option)


def cmd_rollout(args: argparse.Namespace) -> Path | None:
    from crs_mujoco.experiments.rollout import rollout

    try:
        out = out_folder(args.out)
        presets.refuse_repeated_set(args.set, sections=("env",))
        fields = {}
        for item in args.set:
            _, name, value = presets.parse_override(item, sections=("env",))
            fields[name] = value
        config = EnvConfig.from_dict(fields)
        records, summary = rollout(
            config,
            args.pursuer_policy,
            args.evader_policy,
            args.episodes,
            args.num_envs,
            args.seed,
            out,
            provenance(),
            progress=not args.quiet,
        )
    except (TypeError, ValueError, RuntimeError) as err:
        raise SystemExit(f"error: {err}") from None
    print(
        f"{args.pursuer_policy} pursuers vs {args.evader_policy} evaders, "
        f"{config.n_pursuers}P/{config.n_evaders}E, boundary={config.boundary}, "
        f"masks={config.pursuer_mask}/{config.evader_mask}{_dynamics(config)}, seed={args.seed}"
    )
    print(format_summary(summary))
    if out is None:
        return None
    print(f"wrote {out}/config.json, episodes.csv, summary.json")
    return out


def _run_sections(args: argparse.Namespace) -> dict:
    sections = presets.load_preset(args.preset)
    presets.refuse_repeated_set(args.set)
    for item in args.set:
        presets.apply_override(sections, item)
    if args.seeds is not None and args.seeds < 1:
        raise ValueError(f"--seeds={args.seeds} must be >= 1")
    options = {
        "train_episodes": ("--episodes", args.episodes, args.episodes),
        "test_episodes": ("--test-episodes", args.test_episodes, args.test_episodes),
        "seeds": ("--seeds", None if args.seeds is None else list(range(args.seeds)), args.seeds),
        "pursuer_policy": ("--pursuer-policy", args.pursuer_policy, args.pursuer_policy),
        "evader_policy": ("--evader-policy", args.evader_policy, args.evader_policy),
        "device": ("--device", args.device, args.device),
    }
    presets.refuse_option_against_set(presets.run_items(args.set), options)
    for name, (_, value, _) in options.items():
        if value is not None:
            sections["run"][name] = value
    return sections


def _log_selection(args: argparse.Namespace, test_episodes: int = 1):
    """The --log-episodes / --log-runs selection; not given, train logs its first test
    episode (`test:0`, nothing without test episodes) and eval nothing."""
    from crs_mujoco.record.mcap.selection import LogSelection

    spec = args.log_episodes
    if spec is None:
        spec = "test:0" if args.command == "train" and test_episodes else "none"
    return LogSelection.parse(spec, args.log_runs)


def cmd_train(args: argparse.Namespace) -> Path:
    from crs_mujoco.experiments.runs import check_log_episodes, check_marl, train

    try:
        out = out_folder(args.out)
        run = presets.build_run(_run_sections(args))
        check_marl(run)  # BenchMARL is there, and its configs build
        log = _log_selection(args, run.test_episodes)
        log.check_runs(len(run.seeds))
        check_log_episodes(log, run)
        device = _device(run, args.device)
    except (TypeError, ValueError) as err:
        raise SystemExit(f"error: {err}") from None
    game = run.game
    if run.marl_sides:  # BenchMARL's budget is in env steps (docs/marl.md: the harness)
        training = f"{run.marl_budget():,} training env steps (BenchMARL) per run +"
    else:
        training = f"{run.train_episodes} train +"
    print(
        f"training {len(run.seeds)} run(s): {run.pursuer_policy} pursuers vs {run.evader_policy} evaders, "
        f"{game.n_pursuers}P/{game.n_evaders}E, boundary={game.boundary}, "
        f"masks={game.pursuer_mask}/{game.evader_mask}{_dynamics(game)}, {training} "
        f"{run.test_episodes} test episodes, device={device}"
    )
    try:
        summary = train(
            run,
            out,
            provenance(),
            not args.quiet,
            log,
            args.log_layout,
            tensorboard=args.tensorboard,
        )
    except (ValueError, RuntimeError) as err:
        raise SystemExit(f"error: {err}") from None
    print(format_summary(summary))
    print(f"wrote {out}/: config.json, checkpoint.pt, policy.pt, episodes.csv, summary.json")
    _print_logs(out / "logs")
    if args.tensorboard:
        print(f"TensorBoard: tensorboard --logdir {out / 'tensorboard'}")
    return out


def _device(run, option: str | None):
    """The run's torch device; a CUDA device torch does not see is a ValueError naming
    the option that asked for it (`option`: the value of --device)."""
    import torch

    if option == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda: torch sees no CUDA device; use --device cpu or auto")
    return run.torch_device()


def _print_logs(folder: Path) -> None:
    index = folder / "index.json"
    if index.is_file():
        files = read_json(index)["files"]
        episodes = sum(len(f["episodes"]) for f in files)
        print(f"episode logs: {len(files)} MCAP file(s), {episodes} episode(s), index {index}")


def cmd_eval(args: argparse.Namespace) -> Path:
    from crs_mujoco.experiments.runs import evaluate

    try:
        out = out_folder(args.out)
        summary, out = evaluate(
            Path(args.run),
            args.episodes,
            args.pursuer_policy,
            args.evader_policy,
            out,
            provenance(),
            progress=not args.quiet,
            log=_log_selection(args),
            log_layout=args.log_layout,
        )
    except (TypeError, ValueError) as err:
        raise SystemExit(f"error: {err}") from None
    print(format_summary(summary))
    print(f"wrote {out}/summary.json")
    _print_logs(out / "logs")
    return out


def _log_options(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument(
        "--log-episodes",
        default=None,
        metavar="SELECTION",
        help="episodes written as MCAP logs under OUT/logs/: comma-separated [train:|test:]"
        "EPISODES, EPISODES = all, all/S, N, A-B or A-B/S (every S-th), per run, from 0; "
        f"'none' logs nothing (default {default})",
    )
    p.add_argument(
        "--log-runs", default="all", help="runs (indices) whose episodes are logged (default all)"
    )
    p.add_argument(
        "--log-layout",
        default="episode",
        choices=("episode", "batch"),
        help="one MCAP file per episode (default) or one per phase",
    )


def add_parsers(sub) -> None:
    """Register `train`, `eval` and `rollout` on the `crs-mujoco` subparsers."""
    policies = (
        "'crs-dqn', 'dqn' (unmasked), 'rule', 'random', or BenchMARL's 'mappo', 'ippo', "
        "'qmix', 'vdn', 'iql', 'masac' (in .venv-benchmarl; docs/marl.md)"
    )
    tr = sub.add_parser(
        "train",
        help="train and test CRS-DQN or BenchMARL runs (resumes into an existing --out)",
    )
    tr.add_argument(
        "--preset", default="paper", help="preset name under train/ or a TOML path (default: paper)"
    )
    tr.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a field: env.rc=5, dqn.lr=3e-4, train_episodes=200 (repeatable)",
    )
    tr.add_argument("--episodes", type=int, default=None, help="training episodes per run")
    tr.add_argument("--test-episodes", type=int, default=None, help="test episodes per run")
    tr.add_argument(
        "--seeds", type=int, default=None, help="number of runs, seeds 0..S-1, trained together"
    )
    tr.add_argument("--pursuer-policy", default=None, help=policies)
    tr.add_argument("--evader-policy", default=None, help=policies)
    tr.add_argument("--device", default=None, help="'auto' (default), 'cpu' or 'cuda'")
    tr.add_argument("--out", required=True, help="run folder")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    tr.add_argument(
        "--tensorboard",
        action="store_true",
        help="also log every episode's metrics and the losses to OUT/tensorboard/ "
        "(needs the tensorboard extra)",
    )
    _log_options(tr, "test:0; none without test episodes")
    tr.set_defaults(func=cmd_train)
    ev = sub.add_parser("eval", help="test a trained run, or fixed policies on its config")
    ev.add_argument("--run", required=True, help="a run folder written by train")
    ev.add_argument(
        "--episodes", type=int, default=None, help="test episodes per run (default: the run's)"
    )
    ev.add_argument(
        "--pursuer-policy", default=None, help="default: the trained one; or 'rule' / 'random'"
    )
    ev.add_argument(
        "--evader-policy", default=None, help="default: the trained one; or 'rule' / 'random'"
    )
    ev.add_argument("--out", default=None, help="folder for the summary (default: RUN/eval-P-vs-E)")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    _log_options(ev, "none")
    ev.set_defaults(func=cmd_eval)
    ro = sub.add_parser("rollout", help="play fixed policies and print the metrics")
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
