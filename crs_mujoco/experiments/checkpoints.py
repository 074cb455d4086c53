"""Checkpoint files (`checkpoint.pt`, `policy.pt`, sweep chunk checkpoints): save and load.

Loading a file runs no code. A `.pt` file is a pickle, and a pickle can name any
function to call (`os.system` among them), so every file is read with torch's
`weights_only` unpickler, which builds tensors, dicts, lists, tuples and plain values
and refuses everything else. What the formats hold beyond those is stored as plain data:

| in memory                                   | in the file                                        |
|---------------------------------------------|----------------------------------------------------|
| a numpy array (`np.ndarray`)                | `{"__numpy__": tensor}` (same dtype, shape, bits)  |
| a numpy scalar (`np.float64(0.5)`, ...)     | `{"__numpy_scalar__": 0-d tensor}`                 |
| a numpy array of Python objects (big ints)  | `{"__numpy_objects__": [items], "shape": [...]}`   |
| a game snapshot type (`SNAPSHOT_TYPES`)     | `{"__object__": "module.Name", "fields": {...}}`   |

and rebuilt on load, bit for bit, so that a resume stays exact. Files written before
this format (crs-mujoco 0.1, whose pickles name modules such as `crs_mujoco.core`, today
`crs_mujoco.game.core`, and 0.2 development files) pickled numpy arrays and the snapshot
types directly: they load through an allow-list of exactly those (`LEGACY_GLOBALS`:
numpy's array and scalar reconstruction, its dtypes, and the snapshot types under their
old and new module names), which builds data and calls nothing else.

Saving goes through a temporary file and a rename, so a killed process never leaves a
half-written checkpoint. Loading turns every way a file can be unreadable (empty,
truncated, random bytes, written by something else, holding code) into one
`CheckpointError` naming the file.
"""

from __future__ import annotations

import dataclasses
import functools
import pickle
import re
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from crs_mujoco.files import atomic_write

LEGACY_MODULES = {
    f"crs_mujoco.{old}": f"crs_mujoco.{new}"
    for old, new in {
        "config": "game.config",
        "rules": "game.params",
        "moves": "game.moves",
        "sensor": "game.sensor",
        "masks": "game.masks",
        "rewards": "game.rewards",
        "observations": "game.observations",
        "starts": "game.starts",
        "core": "game.core",
        "policies": "game.policies",
        "metrics": "game.metrics",
        "batched": "sim.batched",
        "dqn": "learn.dqn",
        "trainer": "learn.trainer",
    }.items()
}
"""Module of a class pickled by crs-mujoco 0.1 -> where the class lives now."""

ARRAY, SCALAR, OBJECTS, OBJECT = "__numpy__", "__numpy_scalar__", "__numpy_objects__", "__object__"
"""The keys that mark a numpy array, a numpy scalar, a numpy array of Python objects and a
snapshot object in a file."""


class CheckpointError(ValueError):
    """A checkpoint file that cannot be read."""


@functools.cache
def snapshot_types() -> dict[str, type]:
    """The classes a checkpoint may hold besides plain data (the env snapshot's state and
    observation, `BatchedPursuit.snapshot`), by `module.Name`: dataclasses and named
    tuples of plain data, rebuilt field by field without running their code."""
    from crs_mujoco.game.core import Observation, State
    from crs_mujoco.game.masks import Aim
    from crs_mujoco.game.sensor import Perception, Reports

    return {
        f"{c.__module__}.{c.__qualname__}": c
        for c in (State, Observation, Perception, Aim, Reports)
    }


def _legacy_globals() -> list:
    """`torch.serialization.safe_globals` for files that pickled numpy and the snapshot
    types directly (see the module docstring)."""
    try:
        from numpy._core import multiarray
    except ImportError:  # numpy 1
        from numpy.core import multiarray

    names: list = [np.ndarray, np.dtype]
    for fn in (multiarray._reconstruct, multiarray.scalar):  # under numpy 1's and 2's names
        names += [(fn, f"numpy.{core}.multiarray.{fn.__name__}") for core in ("core", "_core")]
    for code in "?bBhHiIlLqQefdgFDGO":
        names.append(type(np.dtype(code)))
    for cls in snapshot_types().values():
        names.append(cls)
        module = cls.__module__
        names += [
            (cls, f"{old}.{cls.__qualname__}")
            for old, new in LEGACY_MODULES.items()
            if new == module
        ]
    return names


# -- plain data -----------------------------------------------------------------------
def to_plain(obj: Any, at: str = "checkpoint") -> Any:
    """`obj` as tensors, dicts, lists, tuples and plain values (see the module docstring);
    a TypeError names the first thing (by its place, `at`) that has no plain form."""
    if obj is None or isinstance(
        obj, (bool, int, float, complex, str, bytes, torch.Tensor, torch.Size, torch.device)
    ):
        return obj  # torch's weights_only unpickler builds sizes and devices too
    if isinstance(obj, np.ndarray) and obj.dtype == object:  # e.g. 128-bit seed entropy
        items = [to_plain(v, f"{at}[{i}]") for i, v in enumerate(obj.ravel().tolist())]
        return {OBJECTS: items, "shape": list(obj.shape)}
    if isinstance(obj, np.ndarray):
        return {ARRAY: _tensor(obj, at)}
    if isinstance(obj, np.generic):
        return {SCALAR: _tensor(np.asarray(obj), at)}
    if type(obj) in (dict, OrderedDict):
        return _same_dict(obj, {k: to_plain(v, f"{at}[{k!r}]") for k, v in obj.items()})
    name = f"{type(obj).__module__}.{type(obj).__qualname__}"
    if name in snapshot_types():
        # a dataclass's fields as they are set (one unpickled from an older file may lack
        # a field added since, which its reader then fills in)
        names = list(vars(obj)) if dataclasses.is_dataclass(obj) else list(obj._fields)
        fields = {n: to_plain(getattr(obj, n), f"{at}.{n}") for n in names}
        return {OBJECT: name, "fields": fields}
    if type(obj) in (list, tuple):
        return type(obj)(to_plain(v, f"{at}[{i}]") for i, v in enumerate(obj))
    raise TypeError(
        f"{at} is a {name}, which a checkpoint cannot hold: store it as tensors, numpy "
        "arrays, dicts, lists and plain values (or add its class to snapshot_types)"
    )


def _same_dict(like: dict, items: dict) -> dict:
    """`items` as a dict of `like`'s type: a module's `state_dict()` is an OrderedDict whose
    `_metadata` (the modules' versions) `load_state_dict` reads."""
    if type(like) is dict:
        return items
    out = OrderedDict(items)
    if hasattr(like, "_metadata"):
        out._metadata = like._metadata  # type: ignore[attr-defined]
    return out


def _tensor(array: np.ndarray, at: str) -> torch.Tensor:
    if array.dtype.kind not in "biufc":
        raise TypeError(f"{at} is a numpy array of dtype {array.dtype}: a checkpoint holds numbers")
    if not (array.flags.c_contiguous and array.flags.writeable and array.dtype.isnative):
        array = np.ascontiguousarray(array, dtype=array.dtype.newbyteorder("="))
    return torch.from_numpy(array)


def from_plain(obj: Any, classes: dict[str, type] | None = None) -> Any:
    """What `to_plain` made of something, rebuilt (anything else is returned as it is,
    so that files of the earlier formats pass through)."""
    classes = snapshot_types() if classes is None else classes
    if isinstance(obj, dict):
        if len(obj) == 1 and ARRAY in obj and isinstance(obj[ARRAY], torch.Tensor):
            return obj[ARRAY].cpu().numpy()
        if len(obj) == 1 and SCALAR in obj and isinstance(obj[SCALAR], torch.Tensor):
            return obj[SCALAR].cpu().numpy()[()]
        if set(obj) == {OBJECTS, "shape"} and isinstance(obj[OBJECTS], list):
            array = np.empty(len(obj[OBJECTS]), dtype=object)
            for i, v in enumerate(obj[OBJECTS]):
                array[i] = from_plain(v, classes)
            return array.reshape(obj["shape"])
        if set(obj) == {OBJECT, "fields"} and isinstance(obj["fields"], dict):
            cls = classes.get(obj[OBJECT])
            if cls is None:
                raise CheckpointError(f"holds an object of an unknown class {obj[OBJECT]!r}")
            fields = {k: from_plain(v, classes) for k, v in obj["fields"].items()}
            return _rebuild(cls, fields)
        return _same_dict(obj, {k: from_plain(v, classes) for k, v in obj.items()})
    if type(obj) in (list, tuple):
        return type(obj)(from_plain(v, classes) for v in obj)
    return obj


def _rebuild(cls: type, fields: dict) -> Any:
    if dataclasses.is_dataclass(cls):
        known = {f.name for f in dataclasses.fields(cls)}
        if set(fields) - known:
            raise CheckpointError(
                f"holds a {cls.__name__} with unknown fields {sorted(set(fields) - known)}"
            )
        obj = object.__new__(cls)
        for name, value in fields.items():
            object.__setattr__(obj, name, value)
        return obj
    try:
        return cls(**fields)  # a named tuple
    except TypeError as err:
        raise CheckpointError(f"holds a {cls.__name__} that does not fit ({err})") from None


# -- files ----------------------------------------------------------------------------
def save(path: Path, obj: Any) -> None:
    """Write `obj` to `path` with torch.save, as plain data (`to_plain`), atomically."""
    plain = to_plain(obj)
    atomic_write(Path(path), lambda f: torch.save(plain, f))


_REFUSED = re.compile(
    r"(Unsupported global: GLOBAL \S+|unsupported GLOBAL \S+|unrecognized function \S+|"
    r"Can only (?:create|build) [^\n]*?but got [^\n]+)"
)
"""What torch's weights_only unpickler says when a file names a function or class it
refuses (as opposed to bytes it cannot parse)."""


def load(path: Path, device: torch.device | str = "cpu", what: str = "checkpoint") -> Any:
    """The object saved at `path` (tensors mapped to `device`), read without running any
    code the file names.

    Raises CheckpointError, naming the file and saying what to do, when the file is
    missing, empty, truncated, not a crs-mujoco checkpoint, or holds anything but data.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such {what} file")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path} is empty: not a {what}; delete it to start over")
    try:
        with torch.serialization.safe_globals(_legacy_globals()):
            data = torch.load(path, map_location=device, weights_only=True)
    except Exception as err:  # torch and pickle raise many kinds on damaged files
        refused = _REFUSED.search(str(err)) if isinstance(err, pickle.UnpicklingError) else None
        if refused is not None:
            raise CheckpointError(
                f"{path} holds something other than tensors and plain data "
                f"({refused.group(1).rstrip('.')}): it was not written by crs-mujoco, or it "
                "was altered; it is not loaded, since loading it could run code. Delete it, "
                f"or put a {what} you trust in its place"
            ) from None
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise CheckpointError(
            f"{path} is not a readable {what} ({type(err).__name__}: {reason}); the file may "
            "be truncated or corrupt: delete it to start over"
        ) from None
    try:
        return from_plain(data)
    except CheckpointError as err:
        raise CheckpointError(f"{path} is not a {what} of this version: it {err}") from None
