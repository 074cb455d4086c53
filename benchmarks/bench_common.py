"""Helpers shared by the benchmark scripts (run as files: `python benchmarks/NAME.py`)."""

from __future__ import annotations

import cProfile
import io
import json
import os
import platform
import pstats
import subprocess
from collections.abc import Callable
from typing import Any


def set_gl() -> None:
    """Offscreen rendering through EGL unless the caller chose another backend."""
    os.environ.setdefault("MUJOCO_GL", "egl")


def git_state() -> str | None:
    """The commit of the checkout, with '+dirty' when crs_mujoco/ has uncommitted changes."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "crs_mujoco"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    if head.returncode != 0:
        return None
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def fmt_rate(x: float | None) -> str:
    return "n/a" if x is None else f"{x:,.0f}"


def verdict(ok: bool | None) -> str:
    return "SKIP" if ok is None else ("PASS" if ok else "FAIL")


def profile_top(work: Callable[[], object], top: int = 10) -> str:
    """cProfile of `work()`: the `top` entries by own time, from the column header on."""
    prof = cProfile.Profile()
    prof.enable()
    work()
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).strip_dirs().sort_stats("tottime").print_stats(top)
    text = buf.getvalue()
    start = text.find("   ncalls")
    return text[start:] if start >= 0 else text


def base_machine_info() -> dict[str, Any]:
    """CPUs, platform, python / numpy / mujoco versions, load, MUJOCO_GL and the commit."""
    import mujoco
    import numpy as np

    info: dict[str, Any] = {
        "cpu_count": os.cpu_count(),
        "cpus_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "cpu_model": None,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "mujoco": mujoco.__version__,
        "loadavg_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "MUJOCO_GL": os.environ.get("MUJOCO_GL"),
    }
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    info["git"] = git_state()
    return info


def emit(data: dict[str, Any], text: str, json_path: str | None) -> dict[str, Any]:
    """Print the report `text`, write `data` to `json_path` when given; returns `data`."""
    print()
    print(text, flush=True)
    if json_path:
        with open(json_path, "w") as f:
            json.dump(data, f, indent=2)
        print(f"\nwrote {json_path}")
    return data
