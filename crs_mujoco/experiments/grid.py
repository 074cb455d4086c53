"""Experiment grids of the paper's section 5: presets expanded into cells, cut into chunks.

A sweep preset is a TOML file under `train/` with the usual `[env]` / `[dqn]` / `[run]`
sections (the base configuration) and a `[grid]` section naming the axes:

    [grid]
    experiment = "delay"          # the name the analysis knows it by
    figures = [9, 10]             # the paper's figures it reproduces (documentation)
    tau = [1, 2, ..., 10]         # a field (bare or 'section.field') -> its values
    team = [{ n_pursuers = 1, n_evaders = 1 }, ...]   # a named axis of field tables

The grid is the product of the axes in file order, times the setting axis (`SETTINGS`,
each named for what it changes from the paper's rules), times the seeds. A cell is one
configuration (a `RunConfig` without seeds); its id is a hash of that configuration, so
the same configuration reached from two presets is one cell, trained once.

Running: cells are grouped by what one `Trainer` batches (the env shape fields of
`game.params.SHAPE_FIELDS` and the run fields of `learn.run.COMMON_FIELDS`; with `mix_teams`
the team sizes are not split, since one Trainer can hold several), and each group's
(cell, seed) runs are cut into chunks of at most `max_runs`, each trained and tested in
lockstep by one Trainer.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from crs_mujoco.experiments import presets as preset_files
from crs_mujoco.game.params import SHAPE_FIELDS
from crs_mujoco.learn.run import COMMON_FIELDS, TEAM_FIELDS, RunConfig

PHYSICAL_OBSTACLES = "random:8"
"""The obstacles of the `physical-obstacles` setting: 8 boxes drawn per episode from its
seed (half sizes 1-5 m), so that a result holds over layouts, not for one map."""
SETTINGS: dict[str, dict[str, Any]] = {
    "exit-paper": {"boundary": "exit", "pursuer_mask": "paper", "evader_mask": "paper"},
    "walled-paper": {"boundary": "wall", "pursuer_mask": "paper", "evader_mask": "paper"},
    "walled-halfplane": {
        "boundary": "wall",
        "pursuer_mask": "halfplane",
        "evader_mask": "halfplane",
    },
    "physical": {
        "dynamics": "physical",
        "boundary": "wall",
        "pursuer_mask": "paper",
        "evader_mask": "paper",
    },
    "physical-obstacles": {
        "dynamics": "physical",
        "boundary": "wall",
        "pursuer_mask": "paper",
        "evader_mask": "paper",
        "obstacles": PHYSICAL_OBSTACLES,
    },
}
"""The setting axis, each named for its boundary and its masks: `exit-paper` is the
paper's rules as written (agents leave play at the edge, the paper's masks);
`walled-paper` changes one thing, walls instead of exits; `walled-halfplane` changes
the masks too (`train/walled.toml`: hover and every move towards the aim). `physical`
is `walled-paper` played by bodies with mass, force limits and contacts (docs/rules.md:
Physical mode), `physical-obstacles` the same among obstacles that block motion and
sight (`PHYSICAL_OBSTACLES`). Everything else is the preset's."""
SETTING_ALIASES = {"literal": "exit-paper", "walled": "walled-halfplane"}
"""Names of earlier versions, still read (rows and grids written with them) and accepted."""
GRID_SETTINGS = ("exit-paper", "walled-paper", "walled-halfplane")
SETTING_GROUPS = {
    "grid": GRID_SETTINGS,
    "all": tuple(SETTINGS),
    "both": ("exit-paper", "walled-halfplane"),
}
"""`--setting grid` (the default): the grid-mode settings; `all`: every setting, the
physical ones too; `both`: the pair of earlier versions' default."""
SETTING_FIELDS = ("boundary", "pursuer_mask", "evader_mask", "dynamics", "obstacles")
"""The env fields the setting axis decides."""


def setting_name(name: str) -> str:
    """The current name of a setting (an earlier version's name is mapped)."""
    return SETTING_ALIASES.get(name, name)


def parse_settings(spec: str | Sequence[str]) -> list[str]:
    """Settings from `all`, `both`, a name, or a comma-separated list (or a sequence) of
    names, in SETTINGS order, each once."""
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    chosen: list[str] = []
    for item in (i.strip() for i in items if i.strip()):
        names = SETTING_GROUPS.get(item, (setting_name(item),))
        for name in names:
            if name not in SETTINGS:
                allowed = [*SETTINGS, *SETTING_GROUPS]
                raise ValueError(
                    f"unknown setting {item!r}: expected names among {allowed} "
                    "(comma-separated for several)"
                )
            chosen.append(name)
    if not chosen:
        raise ValueError("no setting given: expected names among " + ", ".join(SETTINGS))
    return [name for name in SETTINGS if name in chosen]


ALL_PRESETS = ("r0", "effectiveness", "delay", "radius", "ratio")
"""`all`: the presets of the paper's Figs. 5-14."""
GRID_KEYS = ("experiment", "figures")
"""Keys of [grid] that describe it rather than name an axis."""
QUICK = {"train_episodes": 4, "test_episodes": 4}
"""--quick: each axis cut to its first and last value, and these episode counts."""
QUICK_DQN = {"learning_starts": 100, "eps_decay_episodes": 2}
MAX_RUNS = 220
"""Runs per Trainer (the batch size measured in benchmarks/train_throughput.py)."""
ID_EXCLUDED = ("seeds", "device", "torch_threads", "checkpoint_every")
"""RunConfig fields that do not define a cell (where and how fast it runs)."""


# -- presets and grids ----------------------------------------------------------------
def sweep_preset_names() -> list[str]:
    """The shipped sweep grids (presets with a [grid] section)."""
    return preset_files.preset_names(grids=True)


def load_sweep_preset(name_or_path: str) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """([grid] table, base sections {'env', 'dqn', 'run'}) of a grid's name or a path."""
    return preset_files.load_sweep_preset(name_or_path, sweep_preset_names() + ["all"])


def _assignments(axis: str, value: Any) -> dict[tuple[str, str], Any]:
    """The fields one axis value sets: {(section, field): value}."""
    if isinstance(value, dict):
        return {preset_files.owner(k): v for k, v in value.items()}
    return {preset_files.owner(axis): value}


@dataclass(frozen=True)
class Cell:
    """One configuration of the grid (a run without seeds)."""

    cell_id: str
    """Hash of the configuration (`cell_id`)."""
    setting: str
    run: Any
    """RunConfig with seeds=(0,)."""
    axes: dict[str, dict[str, Any]]
    """{experiment: {axis: value}} for every experiment that holds this cell."""

    @property
    def experiments(self) -> list[str]:
        return sorted(self.axes)


def _canonical(value: Any) -> Any:
    """Numbers as floats, so that rd = 20 (a TOML integer) and rd = 20.0 name one cell."""
    if isinstance(value, dict):
        return {k: _canonical(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    return value


ID_FIELDS_V1 = {
    "env": (
        "arena_size",
        "boundary",
        "dynamics",
        "evader_mask",
        "max_steps",
        "n_evaders",
        "n_pursuers",
        "observation",
        "physics_substeps",
        "pursuer_mask",
        "r0",
        "rc",
        "rd",
        "scenario",
        "tau",
    ),
    "dqn": (
        "adam_eps",
        "batch_size",
        "buffer_size",
        "double",
        "eps_decay_episodes",
        "eps_end",
        "eps_start",
        "gamma",
        "hidden",
        "learning_starts",
        "loss",
        "lr",
        "share_network",
        "target_sync",
    ),
}
"""The EnvConfig and DQNConfig fields of the first row format. A field added since is
left out of the cell id while it has its default, so that every configuration of
before names the same cell as it did (its rows stay valid and resumable)."""


def _id_data(run: RunConfig) -> dict:
    data = run.to_dict()
    for name in ID_EXCLUDED:
        data.pop(name)
    defaults = RunConfig().to_dict()
    for section, known in ID_FIELDS_V1.items():
        for name in list(data[section]):
            if name not in known and data[section][name] == defaults[section][name]:
                del data[section][name]
    return data


def cell_id(run: RunConfig) -> str:
    """A stable name of a configuration: hash of its RunConfig without ID_EXCLUDED (and
    without the fields added since the first row format while they hold their defaults)."""
    data = _id_data(run)
    text = json.dumps(_canonical(data), sort_keys=True, separators=(",", ":"))
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def expand(
    presets: Sequence[str],
    setting: str | Sequence[str] = "grid",
    quick: bool = False,
    overrides: Sequence[str] = (),
    train_episodes: int | None = None,
    test_episodes: int | None = None,
) -> list[Cell]:
    """Every cell of the presets' grids, in each setting (`parse_settings`); cells shared
    by presets merged.

    `overrides` are `[section.]field=value` items applied to every base configuration
    (they may not set a setting field or an axis field).
    """
    settings = parse_settings(setting)
    names: list[str] = []
    for name in presets:
        names.extend(ALL_PRESETS if name == "all" else [name])
    if not names:
        raise ValueError("no preset given")
    preset_files.refuse_repeated_set(overrides)
    set_run = preset_files.run_items(overrides)
    if "seeds" in set_run:
        raise ValueError(f"--set {set_run['seeds']}: a sweep's seeds are 0..S-1 of --seeds S")
    preset_files.refuse_option_against_set(
        set_run,
        {
            "train_episodes": ("--episodes", train_episodes, train_episodes),
            "test_episodes": ("--test-episodes", test_episodes, test_episodes),
        },
    )
    cells: dict[str, Cell] = {}
    for name in names:
        grid, base = load_sweep_preset(name)
        experiment = str(grid["experiment"])
        axes = {k: v for k, v in grid.items() if k not in GRID_KEYS}
        for axis, values in axes.items():
            if not isinstance(values, list) or not values:
                raise ValueError(f"preset {name}: axis {axis!r} needs a non-empty list of values")
            for value in values:
                _assignments(axis, value)  # fails early on an unknown field
        if quick:
            axes = {k: [v[0], v[-1]] if len(v) > 1 else v for k, v in axes.items()}
        for item in overrides:
            preset_files.apply_override(base, item)
            key = item.split("=", 1)[0]
            sec_field = preset_files.owner(key)
            if sec_field[0] == "env" and sec_field[1] in SETTING_FIELDS:
                raise ValueError(f"--set {key}: the setting axis decides {sec_field[1]}")
            for axis, values in axes.items():
                if any(sec_field in _assignments(axis, v) for v in values):
                    raise ValueError(f"--set {key}: preset {name} varies it (axis {axis!r})")
        run = base["run"]
        if quick:  # its episode counts, where --set gives none (as for its dqn fields)
            run.update({k: v for k, v in QUICK.items() if k not in set_run})
            base["dqn"] = {**QUICK_DQN, **base["dqn"]}
        if train_episodes is not None:
            run["train_episodes"] = train_episodes
        if test_episodes is not None:
            run["test_episodes"] = test_episodes
        run["seeds"] = [0]
        for set_name in settings:
            for combo in itertools.product(*axes.values()):
                sections = {k: dict(v) for k, v in base.items()}
                for field_name, value in SETTINGS[set_name].items():
                    if field_name in sections["env"]:
                        raise ValueError(
                            f"preset {name} sets env.{field_name}: the setting axis decides it"
                        )
                    sections["env"][field_name] = value
                for axis, value in zip(axes, combo):
                    for (section, field_name), v in _assignments(axis, value).items():
                        preset_files.set_field(sections, section, field_name, v)
                try:
                    cfg = preset_files.build_run(sections)
                except (TypeError, ValueError) as err:
                    raise ValueError(
                        f"preset {name}, cell {dict(zip(axes, combo))}: {err}"
                    ) from None
                if cfg.test_episodes < 1:
                    raise ValueError(f"preset {name}: a sweep needs test_episodes >= 1")
                cid = cell_id(cfg)
                point = {"setting": set_name, **dict(zip(axes, combo))}
                if cid in cells:
                    cells[cid].axes[experiment] = point
                else:
                    cells[cid] = Cell(cid, set_name, cfg, {experiment: point})
    return list(cells.values())


def group_key(run, mix_teams: bool = False) -> str:
    """Cells with equal keys share a Trainer: of one team size, or of any with `mix_teams`."""
    game = run.game
    fields = [f for f in SHAPE_FIELDS if not (mix_teams and f in TEAM_FIELDS)]
    shape = {name: getattr(game, name) for name in fields}
    common = {name: getattr(run, name) for name in COMMON_FIELDS}
    common["dqn"] = dataclasses.asdict(common["dqn"])
    return json.dumps({"shape": shape, "common": common}, sort_keys=True, default=list)


@dataclass(frozen=True)
class Chunk:
    """Runs trained together by one Trainer: [(cell, seed), ...]."""

    members: tuple[tuple[Cell, int], ...]

    @property
    def chunk_id(self) -> str:
        keys = ",".join(f"{c.cell_id}-s{s}" for c, s in self.members)
        return hashlib.sha1(keys.encode()).hexdigest()[:12]


def chunks(
    cells: Sequence[Cell],
    seeds: Sequence[int],
    max_runs: int = MAX_RUNS,
    mix_teams: bool = False,
) -> list[Chunk]:
    """The grid's runs cut into Trainer-sized chunks of one group each, evenly sized.

    The cut depends on the grid and the seeds only (not on what is finished), so a
    resumed sweep finds its chunks' checkpoints again. Each team size has chunks of its
    own, unless `mix_teams` (one Trainer then holds several team sizes: fewer, larger
    chunks, each lockstep stepping an env per team size). On the 2-core CPU mixing was
    slower (`benchmarks/sweep_throughput.py --end-to-end 20,10`: the whole walled grid at
    one seed took 117 s in 6 chunks of one team size, 140 s in 2 mixed chunks of 111):
    it is meant for a device whose lockstep costs its kernel launches (a GPU).
    """
    if max_runs < 1:
        raise ValueError(f"max_runs={max_runs} must be >= 1")
    groups: dict[str, list[tuple[Cell, int]]] = {}
    for cell in cells:
        for seed in seeds:
            groups.setdefault(group_key(cell.run, mix_teams), []).append((cell, seed))
    out = []
    for members in groups.values():
        n = math.ceil(len(members) / max_runs)
        size = math.ceil(len(members) / n)
        for i in range(n):
            out.append(Chunk(tuple(members[i * size : (i + 1) * size])))
    return out
