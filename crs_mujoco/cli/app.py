"""The `crs-mujoco` command line: one subcommand per job.

| command   | what it does                                                        | module       |
|-----------|---------------------------------------------------------------------|--------------|
| `train`   | train and test CRS-DQN or BenchMARL runs from a preset (resumes)     | `cli.runs`   |
| `eval`    | test a trained run, or fixed policies on its config                  | `cli.runs`   |
| `rollout` | play fixed policies of both sides and print the metrics             | `cli.runs`   |
| `sweep`   | train and test every cell of an experiment grid                     | `cli.sweep`  |
| `replay`  | summarise, verify (re-simulate) or render MCAP episode logs          | `cli.media`  |
| `render`  | play a trained run's test episodes into an mp4                       | `cli.media`  |
| `analyze` | results table, verdicts and figures of sweep rows                   | `cli.analyze`|
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from crs_mujoco.cli import analyze, media, runs, sweep


def _version() -> str:
    from crs_mujoco import __version__

    return f"crs-mujoco {__version__}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="crs-mujoco",
        description="Multi-agent pursuit under communication delay and range limits, on MuJoCo.",
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True)
    runs.add_parsers(sub)
    sweep.add_parser(sub)
    media.add_parsers(sub)
    analyze.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> Path | int | None:
    """Run one command. A failure the command foresees is a one-line `SystemExit("error:
    ...")`; any other failure to read or write a file (an OSError) becomes one too,
    `error: PATH: reason`, instead of a traceback. SIGINT (Ctrl-C) and SIGTERM end the
    command with one line saying what was saved and how to resume, and the exit status
    130 / 143 (`experiments.interrupts`): a training or sweep first ends the lockstep in
    flight and writes its checkpoint."""
    from crs_mujoco.experiments import interrupts

    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    try:
        with interrupts.handled():
            return args.func(args)
    except OSError as err:
        raise SystemExit(f"error: {os_error(err)}") from None
    except interrupts.Interrupted as stop:
        print(interrupted_line(stop.name, stop.saved, argv), file=sys.stderr)
        raise SystemExit(stop.status) from None


def interrupted_line(signal_name: str, saved: str | None, argv: list[str]) -> str:
    """What an interrupted command says: what it saved and how to go on."""
    import shlex

    again = shlex.join(["crs-mujoco", *map(str, argv)])
    if saved is None:
        return f"interrupted by {signal_name}: nothing more saved; to go on, run it again: {again}"
    return f"interrupted by {signal_name}: checkpoint written to {saved}; resume with: {again}"


def os_error(err: OSError) -> str:
    """`PATH: reason` of an OSError (the reason alone when it names no file)."""
    reason = err.strerror or str(err) or type(err).__name__
    if err.filename is None:
        return reason
    if err.filename2 is not None:
        return f"{err.filename} -> {err.filename2}: {reason}"
    return f"{err.filename}: {reason}"


def console_main() -> int:
    """Entry point of the `crs-mujoco` console script (exit status 0 on success; 130 for
    a Ctrl-C that came before a command could handle it, with one line, no traceback)."""
    try:
        result = main(sys.argv[1:])
    except KeyboardInterrupt:
        print(interrupted_line("SIGINT", None, sys.argv[1:]), file=sys.stderr)
        return 128 + signal.SIGINT
    return result if isinstance(result, int) and not isinstance(result, bool) else 0
