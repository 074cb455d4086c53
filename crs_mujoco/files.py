"""Self-describing, atomically written outputs: JSON, CSV, provenance and summaries.

Also the checks every command makes on its paths before doing any work: an output
folder or file that cannot be written (`writable_folder`, `writable_file`) and a JSON
file that cannot be read (`read_json`) are a `ValueError` naming the path and why.

Every file is written to a temporary beside it and renamed into place when complete
(`atomic_write`; the MCAP logs and the videos do the same through `make_temporary`). A
temporary is named `.NAME.PID@HOST.XXXXXXXX.tmp`: the process and machine writing it, so
that one a killed process left behind is told from one still being written and removed
by the next command that writes into its folder (`remove_stale_temporaries`). A write
that fails (a full disk, `File too large`) is an OSError naming the file.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
import re
import socket
import subprocess
import tempfile
from pathlib import Path
from typing import Any

_UMASK = os.umask(0)
os.umask(_UMASK)


TEMPORARY_NAME = re.compile(
    r"^\.(?P<name>.*)\.(?P<pid>[0-9]+)@(?P<host>[A-Za-z0-9_-]+)\.[a-z0-9_]+\.tmp$"
)
"""A temporary's name (`make_temporary`): `.NAME.PID@HOST.XXXXXXXX.tmp`."""
_NAME_CHARS = 100
"""At most this many characters of the target's name go into its temporary's name (the
name is for people; the pid and host tell whose it is), so a long name still fits."""
_PID_REUSE_SLACK_S = 2.0
"""Seconds of clock granularity allowed when comparing a process's start with a file's
modification time (the kernel's boot time is whole seconds)."""


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "-", socket.gethostname()) or "localhost"


_TIDIED: set[Path] = set()
"""Folders this process has removed stale temporaries from (once is enough: a later
stale one is the next process's to remove)."""


def make_temporary(path: Path) -> tuple[int, Path]:
    """Create an empty temporary file beside `path`, to be renamed onto it when complete:
    (an open file descriptor, its path). Its name, `.NAME.PID@HOST.XXXXXXXX.tmp`, says
    which process on which machine writes it. The first call of a process for a folder
    also removes the temporaries that killed processes left there
    (`remove_stale_temporaries`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    folder = path.parent.resolve()
    if folder not in _TIDIED:
        remove_stale_temporaries(folder)
        _TIDIED.add(folder)
    prefix = f".{path.name[:_NAME_CHARS]}.{os.getpid()}@{_host()}."
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=prefix, suffix=".tmp")
    return fd, Path(tmp)


def remove_stale_temporaries(folder: Path) -> list[Path]:
    """Remove from `folder` (not its subfolders) the temporaries (`make_temporary`'s
    `.NAME.PID@HOST.XXXXXXXX.tmp`) whose writer is gone: a process killed before it
    could rename or remove its temporary. Returns the paths removed.

    A temporary is stale when it was made on this machine (HOST; a folder shared over a
    network may hold another machine's, which are never touched) and no live process
    has its PID, or the process that has it now started after the temporary was last
    written (the pid was reused). A temporary of a live process, this one included, is
    never removed. Files of other names (a temporary of an older version, which names
    no process) are left alone. Call it where a command starts writing into a folder;
    `atomic_write`, the MCAP logs and the videos call it (once per folder and process)
    through `make_temporary`. A missing folder holds nothing to remove.
    """
    folder = Path(folder)
    try:
        names = os.listdir(folder)
    except (FileNotFoundError, NotADirectoryError):
        return []
    host = _host()
    removed = []
    for name in names:
        match = TEMPORARY_NAME.match(name)
        if match is None or match["host"] != host:
            continue
        path = folder / name
        try:
            written = path.stat().st_mtime
        except FileNotFoundError:  # its writer renamed or removed it meanwhile
            continue
        if _process_alive_since(int(match["pid"]), written):
            continue
        try:
            path.unlink()
        except FileNotFoundError:  # another process removed it first
            continue
        removed.append(path)
    return removed


def _process_alive_since(pid: int, time_s: float) -> bool:
    """Whether a live process with `pid` exists that started no later than `time_s` (a
    Unix time), so that it may be the one that wrote a file at that time."""
    if pid == 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        pass
    except OverflowError:  # not a pid at all
        return False
    started = _process_start_s(pid)
    if started is None:  # no /proc to say more: the pid is live, assume it is the writer
        return True
    if started == "zombie":
        return False
    return started <= time_s + _PID_REUSE_SLACK_S


def _process_start_s(pid: int) -> float | str | None:
    """The Unix time a live process started, "zombie" for one that has ended but not been
    reaped, None where /proc cannot say (not Linux)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        boot = next(
            float(line.split()[1])
            for line in Path("/proc/stat").read_text().splitlines()
            if line.startswith("btime ")
        )
    except (OSError, StopIteration, ValueError):
        return None
    fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) "; comm may hold spaces
    if fields[0] in ("Z", "X"):
        return "zombie"
    return boot + int(fields[19]) / os.sysconf("SC_CLK_TCK")


def atomic_write(path: Path, write) -> None:
    """Call write(binary_file) on a temporary file beside `path` (`make_temporary`), then
    rename it into place, so that a killed process never leaves a half-written file. A
    write that fails leaves the old file as it was and raises an OSError naming `path`
    (a full disk, `File too large`)."""
    path = Path(path)
    fd, tmp = make_temporary(path)
    try:
        try:
            with os.fdopen(fd, "wb") as f:
                write(f)
        except OSError as err:
            raise named(err, path) from None
        move_into_place(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def move_into_place(tmp: Path, path: Path) -> None:
    """Rename the complete temporary `tmp` (`make_temporary`'s) onto `path`, with the
    permissions a new file gets (mkstemp makes 0600)."""
    os.chmod(tmp, 0o666 & ~_UMASK)
    os.replace(tmp, path)


def named(err: OSError, path: Path) -> OSError:
    """`err` naming `path`, when it names no file (a write to an open file, such as one
    the `File too large` limit or a full disk stopped, names none)."""
    if err.filename is not None:
        return err
    return type(err)(err.errno, err.strerror or str(err) or type(err).__name__, str(path))


def finite(data: Any) -> Any:
    """`data` with every non-finite float (NaN, +-inf) replaced by None, so that it can be
    written as JSON (which has no NaN): dicts, lists and tuples are copied, the rest kept."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: finite(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [finite(v) for v in data]
    return data


def write_json(path: Path, data: Any) -> None:
    """Write `data` as strict JSON (non-finite floats as null), atomically."""
    text = json.dumps(finite(data), indent=2, allow_nan=False) + "\n"
    atomic_write(path, lambda f: f.write(text.encode()))


def write_csv(path: Path, rows: list[dict]) -> None:
    text = io.StringIO()
    if rows:
        writer = csv.DictWriter(text, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    atomic_write(path, lambda f: f.write(text.getvalue().encode()))


def read_json(path: Path) -> Any:
    """The JSON value in `path`; a missing, unreadable or invalid file is a ValueError
    naming the path."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    try:
        return json.loads(path.read_bytes())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path} is not valid JSON ({err})") from None


def read_rows(source: Path) -> list[dict]:
    """The result rows of `source`: a sweep folder (its `rows/*.json`), a folder holding a
    consolidated `rows.jsonl.gz`, or such a file (gzip or plain, one JSON row a line). A
    ValueError names the path and what is wrong."""
    import gzip

    source = Path(source)
    if source.is_dir():
        if (source / "rows").is_dir():
            return [read_json(p) for p in sorted((source / "rows").glob("*.json"))]
        if not (source / "rows.jsonl.gz").is_file():
            raise ValueError(
                f"{source} is neither a sweep folder nor holds rows.jsonl.gz: a folder without rows/"
            )
        source = source / "rows.jsonl.gz"
    if not source.is_file():
        raise ValueError(f"no such sweep folder or row file: {source} (no such file or folder)")
    opener = gzip.open if source.suffix == ".gz" else open
    rows = []
    try:
        with opener(source, "rt") as f:
            for number, line in enumerate(f, 1):
                if line.strip():
                    try:
                        rows.append(json.loads(line))
                    except json.JSONDecodeError as err:
                        raise ValueError(
                            f"{source}: line {number} is not valid JSON ({err})"
                        ) from None
    except (OSError, EOFError, UnicodeDecodeError) as err:
        raise ValueError(f"{source}: not a gzip file of JSON rows ({err})") from None
    return rows


def _blocker(path: Path) -> tuple[Path, str] | None:
    """Why a folder cannot be created at `path` (or used, when it exists): (the path that
    blocks it, as the caller wrote it, and why), or None."""
    path = Path(path)
    for candidate in (path, *path.parents):
        if candidate.exists() or candidate == Path(candidate.anchor or "."):
            if not candidate.is_dir():
                return candidate, "is a file, not a folder"
            if not os.access(candidate, os.W_OK | os.X_OK):
                return candidate, "is not writable"
            return None
    return None


def writable_folder(out: Path, option: str = "--out") -> Path:
    """Check, before any work is done, that the output folder `out` (given as `option`)
    is a writable folder or can be created as one; returns it. Otherwise a ValueError
    names the path that blocks it: `--out A/out cannot be written: A is a file, not a folder`."""
    out = Path(out)
    blocked = _blocker(out)
    if blocked is not None:
        raise ValueError(f"{option} {out} cannot be written: {blocked[0]} {blocked[1]}")
    return out


def writable_file(path: Path, option: str, expected: str = "a file path") -> Path:
    """Check, before any work is done, that the output file `path` (given as `option`)
    can be written: not a folder, and its folder exists or can be created; returns it.
    `expected` says what the option takes (e.g. "an .mp4 file path")."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{option} {path} is a folder: expected {expected}")
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{option} {path} cannot be written: {path} is not writable")
    blocked = _blocker(path.parent)
    if blocked is not None:
        raise ValueError(f"{option} {path} cannot be written: {blocked[0]} {blocked[1]}")
    return path


TRAINING_FILES = ("checkpoint.pt", "policy.pt")
"""The files that make a folder a training run's."""


FOLDER_KINDS = {
    "train": ("a training run", TRAINING_FILES),
    "sweep": ("a sweep", ("grid.json",)),
    "analysis": ("an analysis", ("verdicts.json",)),
}
"""Each folder-writing command, what it calls its folder and the files that mark one."""


def refuse_foreign_folder(out: Path, command: str) -> None:
    """Refuse to write the results of `command` (a key of FOLDER_KINDS, or eval, rollout)
    into a folder another command made (a training run, a sweep, an analysis), where its
    files would mix with, or replace, that command's results. A folder of `command`'s own
    kind is its to resume or remake."""
    out = Path(out)
    for maker, (kind, markers) in FOLDER_KINDS.items():
        held = [name for name in markers if (out / name).is_file()]
        if held and maker != command:
            how = f"crs-mujoco {maker}"
            raise ValueError(
                f"--out {out} holds {kind} ({held[0]}, written by {how}): {command} would "
                "mix its results with that folder's or overwrite them; choose another --out"
            )


PROVENANCE_KEYS = ("versions", "python", "git_revision")
"""Keys of `provenance()`: they say what made a result, not which result it is."""


def first_difference(
    there: Any, here: Any, at: str = "", labels: tuple[str, str] = ("there", "here")
) -> str | None:
    """'key: A there, B here' for the first place two JSON values differ, else None
    (`labels` name the two sides)."""
    if isinstance(there, dict) and isinstance(here, dict):
        for key in sorted(set(there) | set(here), key=str):
            inner = f"{at}.{key}" if at else key
            found = first_difference(there.get(key), here.get(key), inner, labels)
            if found is not None:
                return found
        return None
    if there != here:
        return f"{at or 'the results'}: {there!r} {labels[0]}, {here!r} {labels[1]}"
    return None


def refuse_other_results(out: Path, command: str, identity: dict) -> None:
    """Refuse to write `command`'s results (eval, rollout) into a folder that holds other
    results: its config.json differs from `identity` (what this command will write there,
    less provenance) and would be overwritten, with its episodes.csv and summary.json.
    The same command again (the same identity) may write its same results again."""
    path = Path(out) / "config.json"
    if not path.is_file():
        return
    try:
        saved = read_json(path)
    except ValueError:
        saved = None
    if not isinstance(saved, dict):
        raise ValueError(
            f"--out {out} holds a config.json that is not a results description: {command} "
            "would overwrite it; choose another --out"
        )
    there = {k: v for k, v in saved.items() if k not in PROVENANCE_KEYS}
    found = first_difference(there, json.loads(json.dumps(identity)))
    if found is not None:
        raise ValueError(
            f"--out {out} holds other results ({found}): {command} would overwrite them; "
            "choose another --out, or repeat that command's options"
        )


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
    for name in ("crs-mujoco", "mujoco", "dm-control", "numpy", "torch", "pettingzoo", "gymnasium"):
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    return {
        "versions": versions,
        "python": platform.python_version(),
        "git_revision": _git_revision(),
    }


def format_summary(summary: dict) -> str:
    """The metrics (docs/rules.md: Metrics) of a summary dict, with their 95% intervals, for people.

    A summary of another phase than "test" (a training without test episodes) says so in
    its first line; a summary of no episodes prints no metrics.
    """
    phase = summary.get("phase", "test")
    if phase == "test":
        head = f"episodes      {summary['episodes']}"
    else:
        name = {"train": "training"}.get(phase, phase)
        head = (
            f"{phase} episodes {summary['episodes']} "
            f"(no test episodes: metrics of the {name} phase)"
        )
    if not summary["episodes"]:
        return f"{head}\nno episodes: no metrics"
    lo, hi = summary["success_ci95"]
    slo, shi = summary["mean_steps_ci95"]
    elo, ehi = summary["exit_ci95"]
    lines = [
        head,
        f"success rate  {summary['success_rate']:.3f}  (95% CI {lo:.3f}-{hi:.3f})",
        f"mean steps    {summary['mean_steps']:.1f}  (95% CI {slo:.1f}-{shi:.1f})",
        f"exit rate     {summary['exit_rate']:.3f}  (95% CI {elo:.3f}-{ehi:.3f})",
    ]
    if len(summary.get("per_run", [])) > 1:
        rates = ", ".join(f"seed {r['seed']}: {r['success_rate']:.2f}" for r in summary["per_run"])
        lines.append(f"per run       {rates}")
    for key, entry in summary.get("crossplay", {}).items():
        lo, hi = entry["success_ci95"]
        lines.append(
            f"cross-play    {key:<18} success {entry['success_rate']:.3f} "
            f"(95% CI {lo:.3f}-{hi:.3f}), mean steps {entry['mean_steps']:.1f}"
        )
    return "\n".join(lines)
