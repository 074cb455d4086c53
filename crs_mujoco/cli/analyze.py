"""`crs-mujoco analyze RUNS... --out DIR`: the results table, verdicts and figures of sweep rows.

The same command as `python -m analysis` in a clone of the repository (the top-level
`analysis/` folder ships in the package as `crs_mujoco.analysis`): RUNS are sweep
folders (`grid.json` + `rows/`) or consolidated row files (`rows.jsonl.gz`), and DIR
receives `rows.jsonl.gz`, `table.csv`, `table.md`, `verdicts.json`, `verdicts.md`,
`training.md` and `figures/` (docs/experiments.md: The analysis).
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "results table, verdicts and figures of sweep rows (as python -m analysis)"


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register `crs-mujoco analyze`."""
    try:
        from crs_mujoco.analysis import aggregate
    except ModuleNotFoundError as err:
        # an editable install made before the analysis shipped maps no crs_mujoco.analysis:
        # the other commands still work, and this one says how to get it
        missing = err.name
        parser = subparsers.add_parser("analyze", help=HELP)
        parser.add_argument("rest", nargs=argparse.REMAINDER)
        parser.set_defaults(func=lambda args: _not_installed(missing))
        return parser
    parser = subparsers.add_parser("analyze", help=HELP, description=aggregate.DESCRIPTION)
    aggregate.add_arguments(parser)
    parser.set_defaults(func=main)
    return parser


def _not_installed(missing: str) -> Path:
    raise SystemExit(
        f"error: the analysis is not installed with this crs_mujoco (no module {missing!r}: "
        "an editable install older than the analysis package); reinstall it, e.g. "
        "pip install -e ."
    )


def main(args: argparse.Namespace) -> Path:
    """Analyse the rows of `args.sources` into `args.out` (one-line errors)."""
    from crs_mujoco.analysis import aggregate

    return aggregate.run(args)
