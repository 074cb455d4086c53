"""`python -m analysis.rebuild [ROOT]`: rebuild every committed result folder from its rows.

A result folder is one `python -m analysis ... --out DIR` wrote: `rows.jsonl.gz` (the
consolidated rows) and `verdicts.json`, whose `meta` records the options it was built
with (bootstrap replicates and seed, `only_experiments`: the experiments it was limited
to, `figures`).
Each folder under ROOT (default `analysis/results`) is rebuilt in place from its own rows
with those options, so the tables, verdicts and figures of every committed result come
back from one command, without training.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from .aggregate import analyze

DEFAULT_ROOT = Path("analysis/results")


def result_folders(root: Path) -> list[Path]:
    """The folders under `root` that hold rows.jsonl.gz and verdicts.json, sorted by name."""
    if not root.is_dir():
        raise ValueError(f"{root} is not a folder of results (expected e.g. {DEFAULT_ROOT})")
    found = sorted(
        d
        for d in root.iterdir()
        if (d / "rows.jsonl.gz").is_file() and (d / "verdicts.json").is_file()
    )
    if not found:
        raise ValueError(
            f"{root} holds no result folder (a folder with rows.jsonl.gz and verdicts.json)"
        )
    return found


def options(folder: Path) -> dict:
    """The options `folder` was built with, from its verdicts.json."""
    try:
        meta = json.loads((folder / "verdicts.json").read_text())["meta"]
        replicates, seed = int(meta["bootstrap_replicates"]), int(meta["bootstrap_seed"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(
            f"{folder / 'verdicts.json'}: no readable meta with bootstrap_replicates and "
            f"bootstrap_seed ({err})"
        ) from None
    experiments = meta.get("only_experiments")
    return {
        "replicates": replicates,
        "seed": seed,
        "experiments": experiments,
        "figures": bool(meta.get("figures", True)),
    }


def rebuild(root: Path = DEFAULT_ROOT, only: Sequence[str] | None = None) -> list[dict]:
    """Rebuild the result folders under `root` (only those named in `only`, if given)."""
    folders = result_folders(Path(root))
    if only is not None:
        names = {f.name for f in folders}
        unknown = sorted(set(only) - names)
        if unknown:
            raise ValueError(f"no result folder {unknown} under {root}; there are {sorted(names)}")
        folders = [f for f in folders if f.name in only]
    done = []
    for folder in folders:
        opts = options(folder)
        start = time.perf_counter()
        result = analyze(
            [folder / "rows.jsonl.gz"],
            folder,
            opts["replicates"],
            opts["seed"],
            opts["figures"],
            opts["experiments"],
        )
        seconds = time.perf_counter() - start
        print(
            f"{folder}: {result['rows']} rows, {result['points']} points, "
            f"{len(result['figures'])} figure files ({seconds:.1f} s)",
            flush=True,
        )
        done.append({"folder": folder, **result})
    return done


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m analysis.rebuild",
        description="Rebuild every committed result folder (tables, verdicts, figures) from its rows.",
    )
    ap.add_argument("root", nargs="?", default=str(DEFAULT_ROOT), help=f"default {DEFAULT_ROOT}")
    ap.add_argument("--only", default=None, metavar="NAME,...", help="only these folders")
    args = ap.parse_args(argv)
    try:
        rebuild(Path(args.root), None if args.only is None else args.only.split(","))
    except ValueError as err:
        raise SystemExit(f"error: {err}") from None


if __name__ == "__main__":
    main(sys.argv[1:])
