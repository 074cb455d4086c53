"""Presets and overrides: the one place that reads `train/*.toml` and parses `--set`.

A preset is a small TOML file with the sections `[env]` (EnvConfig), `[dqn]` (DQNConfig),
`[marl]` (MarlConfig: BenchMARL's algorithms) and `[run]` (RunConfig); a sweep grid has a
`[grid]` section too. `--set` overrides are `[section.]field=value`: a bare field must
belong to exactly one section, and the value is parsed as JSON where it can be (`rc=5`,
`hidden=[32,32]`, `boundary=wall`). A key of one of MarlConfig's tables is
`marl.TABLE.KEY` (`marl.experiment.lr=1e-4`).
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from crs_mujoco import resources
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.learn.config import MARL_TABLES, DQNConfig, MarlConfig
from crs_mujoco.learn.run import RunConfig

SECTIONS = {"env": EnvConfig, "dqn": DQNConfig, "marl": MarlConfig, "run": RunConfig}
"""Preset section -> the config class its fields belong to."""
GRID = "grid"
"""The section that makes a preset a sweep grid."""

Sections = dict[str, dict[str, Any]]


def preset_dir() -> Path:
    """The folder of the shipped presets (`train/` in the repository)."""
    return resources.presets_dir()


def _read(path: Path) -> dict[str, Any]:
    with path.open("rb") as f:
        try:
            return tomllib.load(f)
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"preset {path} is not valid TOML: {err}") from None


def _is_grid(path: Path) -> bool:
    try:
        return GRID in _read(path)
    except (OSError, ValueError):
        return False


def preset_names(grids: bool = False) -> list[str]:
    """The shipped training presets, or with `grids` the sweep grids."""
    return sorted(p.stem for p in preset_dir().glob("*.toml") if _is_grid(p) == grids)


def read_preset_file(name_or_path: str, known: list[str]) -> tuple[Path, dict[str, Any]]:
    """(path, parsed TOML) of a shipped preset's name or a TOML path; `known` names the
    presets listed when the name is unknown."""
    path = Path(name_or_path)
    if not path.suffix:
        path = preset_dir() / f"{name_or_path}.toml"
    if not path.is_file():
        raise ValueError(f"unknown preset {name_or_path!r}: no file {path}; presets: {known}")
    return path, _read(path)


def _sections(path: Path, data: dict[str, Any], extra: tuple[str, ...] = ()) -> Sections:
    unknown = sorted(set(data) - set(SECTIONS) - set(extra))
    if unknown:
        raise ValueError(
            f"preset {path}: unknown section(s) {unknown}; sections: {sorted(SECTIONS) + list(extra)}"
        )
    for name in SECTIONS:
        if not isinstance(data.get(name, {}), dict):
            raise ValueError(f"preset {path}: [{name}] must be a table of fields")
    return {name: dict(data.get(name, {})) for name in SECTIONS}


def load_preset(name_or_path: str) -> Sections:
    """A training preset's sections {'env': {...}, 'dqn': {...}, 'run': {...}}."""
    path, data = read_preset_file(name_or_path, preset_names())
    if GRID in data:
        shown = path.stem if path.parent == preset_dir() else path
        raise ValueError(
            f"preset {path} is an experiment grid (it has a [grid] section): run it with "
            f"`crs-mujoco sweep {shown}`; training presets: {preset_names()}"
        )
    return _sections(path, data)


def load_sweep_preset(name_or_path: str, known: list[str]) -> tuple[dict[str, Any], Sections]:
    """([grid] table, base sections) of a sweep grid; `known` lists the grids."""
    path, data = read_preset_file(name_or_path, known)
    grid = data.pop(GRID, {})
    if not isinstance(grid, dict):
        raise ValueError(f"preset {path}: [grid] must be a table of axes")
    grid = dict(grid)
    grid.setdefault("experiment", path.stem)
    return grid, _sections(path, data, (GRID,))


# -- overrides -------------------------------------------------------------------------
def fields_of(section: str) -> set[str]:
    """The fields a `[section]` may set (RunConfig's own, without its env and dqn)."""
    return {f.name for f in dataclasses.fields(SECTIONS[section])} - set(SECTIONS)


def owner(key: str, sections: tuple[str, ...] = tuple(SECTIONS)) -> tuple[str, str]:
    """(section, field) of `[section.]field`, among `sections`; a bare field must belong
    to exactly one of them."""
    if "." in key:
        section, name = key.split(".", 1)
        if section in sections and name in fields_of(section):
            return section, name
        table, _, inner = name.partition(".")
        if section == "marl" and section in sections and table in MARL_TABLES and inner:
            return section, name  # a key of one of MarlConfig's tables
    else:
        owners = [s for s in sections if key in fields_of(s)]
        if len(owners) == 1:
            return owners[0], key
    every = sorted(f"{s}.{n}" for s in sections for n in fields_of(s))
    raise ValueError(f"--set: {key!r} is not a field; fields: {every}")


def parse_override(item: str, sections: tuple[str, ...] = tuple(SECTIONS)) -> tuple[str, str, Any]:
    """`[section.]field=value` -> (section, field, value); the value parsed as JSON where
    it is JSON, else kept as text."""
    if "=" not in item:
        raise ValueError(f"--set expects field=value; got {item!r}")
    key, raw = item.split("=", 1)
    section, name = owner(key.strip(), sections)
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return section, name, value


def run_items(items: Sequence[str]) -> dict[str, str]:
    """The run fields `--set` items give -> the (last) item giving each."""
    given = {}
    for item in items:
        if "=" in item:  # else apply_override says what is wrong with it
            section, name = owner(item.split("=", 1)[0].strip())
            if section == "run":
                given[name] = item
    return given


def refuse_option_against_set(given: dict[str, str], options: dict[str, tuple]) -> None:
    """Refuse an option and a `--set` item that give one run field different values
    (`--episodes 5` and `--set train_episodes=10`): which was meant cannot be told.
    `given`: `run_items`; `options`: run field -> (option, the value it sets or None when
    not given, the option's value as written)."""
    for name, (option, value, shown) in options.items():
        if value is not None and name in given and parse_override(given[name])[2] != value:
            raise ValueError(
                f"{option} {shown} and --set {given[name]} set run.{name} to different "
                "values: give one of them"
            )


def refuse_repeated_set(items: Sequence[str], sections: tuple[str, ...] = tuple(SECTIONS)) -> None:
    """Refuse two `--set` items that give one field different values (`--set
    dqn.lr=1e-3 --set lr=1e-4`): which was meant cannot be told (the last one won). The
    same value twice is harmless and accepted."""
    given: dict[tuple[str, str], tuple[str, Any]] = {}
    for item in items:
        section, name, value = parse_override(item, sections)
        if (section, name) in given and given[section, name][1] != value:
            raise ValueError(
                f"--set {given[section, name][0]} and --set {item} set {section}.{name} to "
                "different values: give it once"
            )
        given.setdefault((section, name), (item, value))


def set_field(sections: Sections, section: str, name: str, value: Any) -> None:
    """Set `section.name` (`owner`'s pair) in preset sections: a field, or a key of one of
    MarlConfig's tables (`experiment.lr`)."""
    table, dot, key = name.partition(".")
    if not dot:
        sections[section][name] = value
        return
    current = sections[section].get(table, {})
    if not isinstance(current, dict):
        raise ValueError(f"--set {section}.{name}: {section}.{table} is not a table")
    sections[section][table] = {**current, key: value}


def apply_override(sections: Sections, item: str) -> tuple[str, str]:
    """Apply one `--set` item to preset sections; returns the (section, field) it set."""
    section, name, value = parse_override(item)
    set_field(sections, section, name, value)
    return section, name


def build_run(sections: Sections) -> RunConfig:
    """The RunConfig of preset sections (unknown fields are an error naming them)."""
    for section, cls in SECTIONS.items():
        bad = sorted(set(sections[section]) - fields_of(section))
        if bad:
            raise ValueError(
                f"{cls.__name__}: unknown field(s) {bad}; known: {sorted(fields_of(section))}"
            )
    env = EnvConfig.from_dict(sections["env"])
    dqn = DQNConfig.from_dict(sections["dqn"])
    marl = MarlConfig.from_dict(sections["marl"])
    return RunConfig(env=env, dqn=dqn, marl=marl, **sections["run"])
