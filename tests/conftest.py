"""Fixtures shared by several test modules."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def one_torch_thread():
    """torch on one thread for a whole module: tiny matmuls are much slower with several
    threads on a busy machine. A module asks for it with
    `pytestmark = pytest.mark.usefixtures("one_torch_thread")`; the thread count comes
    back at the module's end."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture()
def run_copy(trained, tmp_path) -> Path:
    """A copy of the run folder of the module's own `trained` fixture (each module that asks
    for this one defines it), for a test to change."""
    out = tmp_path / "run"
    shutil.copytree(trained, out)
    return out
