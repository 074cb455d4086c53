"""Loading a file someone sent you runs no code (`experiments.checkpoints`).

A `.pt` file is a pickle, and a pickle may name any function to call: a `policy.pt`
whose pickle calls `os.system` ran the command during `eval --run`, a `checkpoint.pt`
on a resume. Every file is now read with torch's `weights_only` unpickler; what the
formats hold besides tensors (numpy arrays, numpy scalars, the env snapshot's named
tuples and dataclasses) is stored as plain data and rebuilt bit for bit.
"""

from __future__ import annotations

import collections
import os
import shlex
from pathlib import Path

import numpy as np
import pytest
import torch
from cli_helpers import error_of
from tiny import TINY

from crs_mujoco.cli import main
from crs_mujoco.experiments import checkpoints

TRAIN = ["train", *TINY, "--episodes", "3", "--test-episodes", "2", "--log-episodes", "none"]


class Payload:
    """Unpickled, it runs a shell command that creates `marker`."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {shlex.quote(str(self.marker))}",))


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A finished tiny run. Read only: copy it to change it."""
    out = tmp_path_factory.mktemp("trained") / "run"
    main([*TRAIN, "--out", str(out)])
    return out


def plant(path: Path, marker: Path) -> None:
    """Rewrite `path` as its own content plus a payload, pickled the ordinary way."""
    data = checkpoints.load(path)
    torch.save({**data, "extra": Payload(marker)}, path)


@pytest.mark.parametrize("name", ["policy.pt", "checkpoint.pt"])
def test_a_file_carrying_a_payload_is_refused_and_never_runs_it(name, run_copy, tmp_path):
    """`eval --run` of a policy.pt and the resume of a checkpoint.pt carrying a
    `__reduce__` payload ran `os.system`; now a one-line error names the file and what
    it names, and the command never runs."""
    marker = tmp_path / "payload-ran"
    plant(run_copy / name, marker)
    argv = (
        ["eval", "--run", run_copy, "--quiet"]
        if name == "policy.pt"
        else [*TRAIN, "--out", run_copy]
    )
    message = error_of(argv)
    assert not marker.exists(), "the payload ran"
    assert "\n" not in message and message.startswith("error: "), message
    assert str(run_copy / name) in message and "system" in message, message
    assert "could run code" in message, message


def test_a_chunk_checkpoint_carrying_a_payload_is_set_aside_unrun(tmp_path, capsys):
    """A sweep's chunk checkpoint is loaded the same way: a payload is reported and the
    file set aside (the chunk is trained from its start), and it never runs."""
    from crs_mujoco.experiments.sweep import _load_chunk_checkpoint

    marker = tmp_path / "payload-ran"
    path = tmp_path / "chunk.pt"
    torch.save({"members": [], "state": Payload(marker)}, path)

    class Chunk:
        chunk_id = "c0"

    assert _load_chunk_checkpoint(path, Chunk()) is None
    assert not marker.exists(), "the payload ran"
    assert "could run code" in capsys.readouterr().err
    assert not path.exists() and path.with_name("chunk.pt.damaged").is_file()


def test_what_a_training_writes_loads_with_torch_alone(trained, tmp_path):
    """checkpoint.pt and policy.pt hold only tensors, dicts, lists and plain values:
    torch.load reads them with weights_only=True and no allow-list."""
    from crs_mujoco.experiments.runs import read_run_config
    from crs_mujoco.learn.run import RunConfig
    from crs_mujoco.learn.trainer import Trainer

    for name in ("checkpoint.pt", "policy.pt"):
        torch.load(trained / name, weights_only=True)
    # and a checkpoint taken in the middle of an episode (env snapshot, replay buffers)
    run = read_run_config(trained)
    assert isinstance(run, RunConfig)
    trainer = Trainer(run)
    for _ in range(30):
        trainer.advance()
    checkpoints.save(tmp_path / "mid.pt", trainer.state_dict())
    raw = torch.load(tmp_path / "mid.pt", weights_only=True)
    assert checkpoints.OBJECT in str(raw["envs"][0]["state"])


def test_plain_data_rebuilds_what_was_saved_bit_for_bit(tmp_path):
    """Arrays keep dtype, shape and bits; numpy scalars stay numpy scalars (a float32
    scalar is not a Python float: arithmetic with it differs); arrays of big ints, named
    tuples, dataclasses and a module's OrderedDict state (with its `_metadata`) survive."""
    from crs_mujoco.game.masks import Aim
    from crs_mujoco.game.sensor import Reports

    module_state = torch.nn.Linear(2, 3).state_dict()
    entropy = np.array([2**100 + 7, 3], dtype=object)
    state = {
        "arrays": [
            (np.arange(12) % 5).astype(dt).reshape(3, 4)[:, ::2] for dt in ("i8", "u4", "f4", "?")
        ],
        "scalars": (np.float32(0.1), np.int64(-3), np.bool_(True)),
        "entropy": entropy,
        "aim": Aim(np.zeros((1, 2, 2), np.int64), np.ones((1, 2), bool), np.full((1, 2), -1)),
        "reports": Reports(np.ones((1, 1, 1, 2)), np.zeros((1, 1, 1), np.int64), np.zeros(3)),
        "module": module_state,
        "rng": np.random.default_rng(5).bit_generator.state,
        7: [1.5, None, "text", float("inf")],
    }
    checkpoints.save(tmp_path / "x.pt", state)
    back = checkpoints.load(tmp_path / "x.pt")
    for a, b in zip(state["arrays"], back["arrays"]):
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)
    for a, b in zip(state["scalars"], back["scalars"]):
        assert type(a) is type(b) and a == b
    assert back["entropy"].dtype == object and back["entropy"].tolist() == entropy.tolist()
    assert type(back["aim"]) is Aim and all(
        np.array_equal(x, y) for x, y in zip(back["aim"], state["aim"])
    )
    assert type(back["reports"]) is Reports
    assert type(back["module"]) is collections.OrderedDict
    assert back["module"]._metadata == module_state._metadata
    assert all(torch.equal(back["module"][k], module_state[k]) for k in module_state)
    assert back["rng"] == state["rng"] and back[7] == state[7]


def test_a_frozen_dataclass_snapshot_is_rebuilt_with_the_fields_it_had(tmp_path):
    """The game State (a frozen dataclass) comes back field for field; one from an older
    file that lacks a field added since comes back without it, as pickle gave it (the
    env's restore fills it in)."""
    from crs_mujoco.game.core import State

    names = [f.name for f in State.__dataclass_fields__.values()]
    full = State(**{n: np.arange(2) + i for i, n in enumerate(names)})
    old = object.__new__(State)
    for n in names:
        if n != "key":
            object.__setattr__(old, n, getattr(full, n))
    checkpoints.save(tmp_path / "s.pt", {"full": full, "old": old})
    back = checkpoints.load(tmp_path / "s.pt")
    assert type(back["full"]) is State
    assert all(np.array_equal(getattr(back["full"], n), getattr(full, n)) for n in names)
    assert "key" not in vars(back["old"]) and set(vars(back["old"])) == set(names) - {"key"}


def test_saving_what_a_checkpoint_cannot_hold_names_its_place(tmp_path):
    with pytest.raises(TypeError, match=r"checkpoint\['runs'\]\[0\] is a .*Path"):
        checkpoints.save(tmp_path / "x.pt", {"runs": [Path("a")]})
    assert not (tmp_path / "x.pt").exists()
