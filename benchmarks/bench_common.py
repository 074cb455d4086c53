"""Helpers shared by the benchmark scripts (run as files: `python benchmarks/NAME.py`)."""

from __future__ import annotations

import os
import subprocess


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
