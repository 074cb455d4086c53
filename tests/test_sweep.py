"""Sweeps: grid expansion, atomic rows, resume, refusals, the local and Ray backends."""

import dataclasses
import json
import os
import shutil

import pytest

from crs_mujoco.cli import main as cli_main
from crs_mujoco.experiments import grid, sweep

TINY = """
[grid]
experiment = "delay"
tau = [1, 3]
team = [{ n_pursuers = 1, n_evaders = 1 }, { n_pursuers = 2, n_evaders = 1 }]

[env]
max_steps = 12

[dqn]
learning_starts = 8
eps_decay_episodes = 2
batch_size = 8

[run]
train_episodes = 3
test_episodes = 3
torch_threads = 1
"""


@pytest.fixture()
def tiny(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return str(path)


def rows_of(out):
    return {p.name: json.loads(p.read_text()) for p in sorted((out / "rows").glob("*.json"))}


# -- expansion ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "preset, per_setting",
    [
        ("r0", 12 * 2),
        ("effectiveness", 6 * 2),
        ("delay", 10 * 6 * 2),
        ("radius", 5 * 5 * 2),
        ("ratio", 5 * 5 * 2),
        ("baselines", 4 * 2),
    ],
)
def test_grid_sizes_per_preset(preset, per_setting):
    for name in grid.SETTINGS:
        assert len(grid.expand([preset], name)) == per_setting
    assert len(grid.expand([preset], "both")) == 2 * per_setting
    assert len(grid.expand([preset], "grid")) == len(grid.expand([preset])) == 3 * per_setting
    assert len(grid.expand([preset], "all")) == len(grid.SETTINGS) * per_setting == 5 * per_setting


def test_the_single_figure_delay_presets_split_delay_into_its_two_figures():
    """delay_one_evader (Fig. 9) and delay_two_evaders (Fig. 10) are delay's two halves:
    the same cells, the same ids, so their rows stand for delay's."""
    whole = {c.cell_id: c for c in grid.expand(["delay"], "walled-paper")}
    one = {c.cell_id: c for c in grid.expand(["delay_one_evader"], "walled-paper")}
    two = {c.cell_id: c for c in grid.expand(["delay_two_evaders"], "walled-paper")}
    assert len(one) == len(two) == 60 and not one.keys() & two.keys()
    assert one.keys() | two.keys() == whole.keys()
    assert {c.run.env.n_evaders for c in one.values()} == {1}
    assert {c.run.env.n_evaders for c in two.values()} == {2}
    assert all(c.run == whole[i].run for i, c in {**one, **two}.items())


def test_cells_carry_the_axis_values_and_the_setting():
    cells = grid.expand(["radius"], "all")
    pairs = {(c.run.env.rd, c.run.env.rc) for c in cells}
    assert pairs == {(10, 5), (20, 10), (30, 15), (40, 20), (50, 25)}
    rules = {
        "exit-paper": ("exit", "paper", "paper"),
        "walled-paper": ("wall", "paper", "paper"),
        "walled-halfplane": ("wall", "halfplane", "halfplane"),
    }
    for name, want in rules.items():
        mine = [c for c in cells if c.setting == name]
        assert len(mine) == 50
        got = {(c.run.env.boundary, c.run.env.pursuer_mask, c.run.env.evader_mask) for c in mine}
        assert got == {want}
        # both sides learn in every setting (the presets' policies)
        assert {(c.run.pursuer_policy, c.run.evader_policy) for c in mine} == {
            ("crs-dqn", "crs-dqn")
        }
    ratio = grid.expand(["ratio"], "exit-paper")
    assert {c.run.env.rd for c in ratio} == {30} and {c.run.env.rc for c in ratio} == {
        6,
        10,
        15,
        20,
        24,
    }
    assert {c.run.pursuer_policy for c in grid.expand(["baselines"], "walled")} == {
        "crs-dqn",
        "dqn",
        "rule",
        "random",
    }


def test_a_cell_shared_by_presets_is_one_cell_in_both_experiments():
    cells = grid.expand(["delay", "radius"], "walled")
    assert len(cells) == 120 + 50 - 10  # rd=20, rc=10, tau=5 for 5 teams x 2 scenarios
    shared = [c for c in cells if len(c.experiments) == 2]
    assert len(shared) == 10 and all(c.run.env.tau == 5 and c.run.env.rd == 20 for c in shared)
    assert shared[0].axes["radius"]["radius"] == {"rd": 20, "rc": 10}
    # radius rd=30 rc=15 is ratio's rc=15 (rd=30): 10 more
    assert len(grid.expand(["delay", "radius", "ratio"], "walled")) == 120 + 50 + 50 - 20


def test_cell_ids_are_stable_and_ignore_where_it_runs():
    a = grid.expand(["delay"], "walled")
    b = grid.expand(["delay"], "walled", overrides=["run.torch_threads=1"])
    assert [c.cell_id for c in a] == [c.cell_id for c in b]
    assert len({c.cell_id for c in a}) == len(a)
    c = grid.expand(["delay"], "walled", train_episodes=50)
    assert not {x.cell_id for x in a} & {x.cell_id for x in c}


def test_quick_takes_the_ends_of_each_axis():
    cells = grid.expand(["delay"], "both", quick=True)
    assert len(cells) == 2 * 2 * 2 * 2
    assert {c.run.env.tau for c in cells} == {1, 10}
    assert {c.run.train_episodes for c in cells} == {grid.QUICK["train_episodes"]}


def test_chunks_batch_team_sizes_together_and_respect_max_runs():
    cells = grid.expand(["delay"], "walled")
    chunks = grid.chunks(cells, [0, 1, 2], max_runs=25, mix_teams=True)
    assert sum(len(ch.members) for ch in chunks) == 360
    assert len(chunks) == 15  # 360 runs in even chunks of at most 25: 15 of 24
    for ch in chunks:
        assert len(ch.members) == 24
    teams = {(c.run.env.n_pursuers, c.run.env.n_evaders) for c, _ in chunks[0].members}
    assert len(teams) > 1, "a chunk holds several team sizes"
    assert [ch.chunk_id for ch in chunks] == [
        ch.chunk_id for ch in grid.chunks(cells, [0, 1, 2], max_runs=25, mix_teams=True)
    ]
    (whole,) = grid.chunks(cells, [0], mix_teams=True)  # the grid at one seed: one Trainer
    assert len(whole.members) == 120
    split = grid.chunks(cells, [0])  # by default one team size a chunk
    assert [len(ch.members) for ch in split] == [20] * 6
    for ch in split:
        assert len({(c.run.env.n_pursuers, c.run.env.n_evaders) for c, _ in ch.members}) == 1


def test_chunks_split_what_one_trainer_cannot_batch():
    cells = grid.expand(["delay"], "walled", quick=True)
    other = [
        dataclasses.replace(c, run=dataclasses.replace(c.run, train_episodes=7)) for c in cells
    ]
    chunks = grid.chunks(cells + other, [0], mix_teams=True)
    assert [len(ch.members) for ch in chunks] == [len(cells), len(cells)]


# -- bad input ------------------------------------------------------------------------
def test_bad_preset_setting_backend_and_overrides(tmp_path):
    with pytest.raises(ValueError, match="unknown preset 'nope'"):
        grid.expand(["nope"])
    with pytest.raises(ValueError, match="unknown setting 'cave'"):
        grid.expand(["delay"], "cave")
    with pytest.raises(ValueError, match="unknown backend 'slurm'"):
        sweep.run_sweep(["delay"], tmp_path / "x", backend="slurm")
    with pytest.raises(ValueError, match="the setting axis decides boundary"):
        grid.expand(["delay"], overrides=["env.boundary=wall"])
    with pytest.raises(ValueError, match="varies it"):
        grid.expand(["delay"], overrides=["env.tau=3"])
    with pytest.raises(ValueError, match="--shard 2/2 is invalid"):
        sweep.run_sweep(["delay"], tmp_path / "x", shard=(2, 2))
    with pytest.raises(SystemExit, match="--shard 'half' is invalid"):
        cli_main(["sweep", "delay", "--shard", "half", "--out", str(tmp_path / "y")])
    with pytest.raises(SystemExit, match="unknown setting"):
        cli_main(["sweep", "delay", "--setting", "cave", "--out", str(tmp_path / "y")])
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_a_bad_axis_field_is_refused(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[grid]\nwarp = [1, 2]\n")
    with pytest.raises(ValueError, match="'warp' is not a field"):
        grid.expand([str(path)])


# -- rows, resume, refusals -----------------------------------------------------------
def test_rows_resume_and_a_different_grid_is_refused(tiny, tmp_path):
    out = tmp_path / "sw"
    first = sweep.run_sweep([tiny], out, setting="walled", progress=False)
    assert first["new_rows"] == 4 and first["skipped"] == 0
    rows = rows_of(out)
    assert len(rows) == 4
    row = next(iter(rows.values()))
    assert row["setting"] == "walled-halfplane" and row["experiments"] == ["delay"]
    assert row["test"]["episodes"] == 3 and len(row["train"]["pursuer_reward"]) == 3
    rate = row["test"]["success_rate"]  # successes of 3 test episodes
    assert any(rate == pytest.approx(k / 3) for k in range(4)), rate
    grid = json.loads((out / "grid.json").read_text())
    assert set(grid["cells"]) == {r["cell_id"] for r in rows.values()}

    # a killed sweep: two rows missing; a rerun trains only those, and rewrites nothing
    names = sorted(rows)
    for name in names[:2]:
        (out / "rows" / name).unlink()
    kept = {n: (out / "rows" / n).stat().st_mtime_ns for n in names[2:]}
    again = sweep.run_sweep([tiny], out, setting="walled", progress=False)
    assert again["new_rows"] == 2 and again["skipped"] == 2
    assert {n: (out / "rows" / n).stat().st_mtime_ns for n in names[2:]} == kept
    redone = rows_of(out)
    for name in names[:2]:  # runs do not depend on their chunk's other runs
        assert sweep.result_part(redone[name]) == sweep.result_part(rows[name])
    assert sweep.run_sweep([tiny], out, setting="walled", progress=False)["new_rows"] == 0

    # more seeds into the same folder extend it
    more = sweep.run_sweep([tiny], out, seeds=2, setting="walled", progress=False)
    assert more["new_rows"] == 4 and len(rows_of(out)) == 8

    # another grid into the same folder: refused, nothing touched
    before = {p.name: p.read_bytes() for p in (out / "rows").glob("*.json")}
    with pytest.raises(ValueError, match="different grid"):
        sweep.run_sweep([tiny], out, setting="both", progress=False)
    with pytest.raises(SystemExit, match="different grid"):
        cli_main(["sweep", tiny, "--setting", "walled", "--episodes", "2", "--out", str(out)])
    assert {p.name: p.read_bytes() for p in (out / "rows").glob("*.json")} == before


def test_a_chunk_killed_mid_training_resumes_from_its_checkpoint(tiny, tmp_path):
    cells = grid.expand([tiny], "walled")
    ones = [c for c in cells if c.run.env.n_pursuers == 1]
    (chunk,) = grid.chunks(ones, [0])  # the 1-pursuer cells: one chunk
    whole: list[dict] = []
    sweep.train_chunk(chunk, set(), whole.append)

    class Killed(Exception):
        pass

    seen = {"episodes": 0}

    def kill_after_some(n):
        seen["episodes"] += n
        if seen["episodes"] >= 5:
            raise Killed

    key = lambda r: (r["cell_id"], r["seed"])  # noqa: E731
    for done in (set(), {key(whole[0])}):  # a fresh chunk; a chunk with one run done before
        ckpt = tmp_path / f"ckpt{len(done)}.pt"
        with pytest.raises(Killed):
            seen["episodes"] = 0
            sweep.train_chunk(chunk, done, lambda r: None, kill_after_some, ckpt, 0.0)
        assert ckpt.is_file()
        resumed: list[dict] = []
        counted = []
        sweep.train_chunk(chunk, done, resumed.append, counted.append, ckpt, 0.0)
        assert not ckpt.exists()
        runs = len(chunk.members) - len(done)
        assert 0 < sum(counted) < runs * 6  # it went on from the checkpoint
        expected = [r for r in whole if key(r) not in done]
        assert [sweep.result_part(r) for r in sorted(resumed, key=key)] == [
            sweep.result_part(r) for r in sorted(expected, key=key)
        ]


def test_unreachable_ray_address_is_a_clear_error_and_loses_no_row(tiny, tmp_path):
    out = tmp_path / "sw"
    sweep.run_sweep([tiny], out, setting="walled", progress=False)
    name = sorted(rows_of(out))[0]
    (out / "rows" / name).unlink()
    before = {p.name: p.read_bytes() for p in (out / "rows").glob("*.json")}
    with pytest.raises(ValueError, match="cannot reach a Ray cluster at '127.0.0.1:9'"):
        sweep.run_sweep(
            [tiny], out, setting="walled", backend="ray", ray_address="127.0.0.1:9", progress=False
        )
    assert {p.name: p.read_bytes() for p in (out / "rows").glob("*.json")} == before


@pytest.mark.slow
def test_ray_backend_gives_the_local_rows(tiny, tmp_path):
    pytest.importorskip("ray")
    local = tmp_path / "local"
    sweep.run_sweep([tiny], local, setting="walled", progress=False)
    remote = tmp_path / "ray"
    summary = sweep.run_sweep(
        [tiny], remote, setting="walled", backend="ray", progress=False, max_runs=2
    )
    import ray

    ray.shutdown()
    assert summary["new_rows"] == 4
    a, b = rows_of(local), rows_of(remote)
    assert sorted(a) == sorted(b)
    for name in a:
        assert sweep.result_part(a[name]) == sweep.result_part(b[name])


def test_team_sizes_batched_together_give_the_rows_of_team_sizes_apart(tiny, tmp_path):
    apart = tmp_path / "apart"
    a = sweep.run_sweep([tiny], apart, setting="walled", progress=False)
    together = tmp_path / "together"
    cli_main(
        ["sweep", tiny, "--setting", "walled", "--mix-teams", "--quiet", "--out", str(together)]
    )
    assert a["chunks"] == 2  # one per team size
    rows_a, rows_b = rows_of(apart), rows_of(together)
    assert sorted(rows_a) == sorted(rows_b) and len(rows_a) == 4
    assert {row["chunk"]["runs"] for row in rows_b.values()} == {4}  # one Trainer, two team sizes
    for name in rows_a:
        assert sweep.result_part(rows_a[name]) == sweep.result_part(rows_b[name])


@pytest.mark.slow
def test_quick_sweep_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "quick"
    cli_main(["sweep", "delay", "--quick", "--setting", "walled", "--quiet", "--out", str(out)])
    text = capsys.readouterr().out
    assert "16 runs" not in text and "8 new rows" in text and "wall time" in text
    assert len(rows_of(out)) == 8
    shutil.rmtree(out / "rows")
    with pytest.raises(SystemExit, match="no preset|unknown preset"):
        cli_main(["sweep", "figs", "--out", str(out)])


def test_shards_split_a_grid_into_disjoint_rows(tiny, tmp_path):
    out = tmp_path / "sw"
    a = sweep.run_sweep([tiny], out, setting="walled", progress=False, shard=(0, 2))
    first = set(rows_of(out))
    b = sweep.run_sweep([tiny], out, setting="walled", progress=False, shard=(1, 2))
    assert a["new_rows"] == 2 and b["new_rows"] == 2  # two chunks: 1 and 2 pursuers
    assert len(rows_of(out)) == 4 and len(first) == 2
    assert sweep.run_sweep([tiny], out, setting="walled", progress=False)["new_rows"] == 0


def test_settings_are_named_for_what_they_change_and_given_as_a_list():
    assert grid.parse_settings("walled-paper") == ["walled-paper"]
    assert grid.parse_settings("walled-halfplane,exit-paper") == ["exit-paper", "walled-halfplane"]
    assert grid.parse_settings(["walled-paper", "walled-paper"]) == ["walled-paper"]
    assert grid.parse_settings("all") == list(grid.SETTINGS)
    assert grid.parse_settings("both") == ["exit-paper", "walled-halfplane"]
    # the names of earlier versions still work, under today's names
    assert grid.parse_settings("literal,walled") == ["exit-paper", "walled-halfplane"]
    with pytest.raises(ValueError, match="unknown setting 'cave': expected names among"):
        grid.parse_settings("walled-paper,cave")
    with pytest.raises(ValueError, match="no setting given"):
        grid.parse_settings("")
    with pytest.raises(ValueError, match="the setting axis decides pursuer_mask"):
        grid.expand(["delay"], "walled-paper", overrides=["env.pursuer_mask=none"])


def test_old_rows_are_read_under_todays_setting_names(tmp_path):
    from analysis.aggregate import load_rows

    row = {
        "cell_id": "abc",
        "seed": 0,
        "setting": "walled",
        "experiments": ["delay"],
        "axes": {"delay": {"setting": "walled", "tau": 3}},
        # what else the analysis reads of a row (analysis.rows.ROW_FIELDS)
        "run": {"env": {"scenario": 1, "n_pursuers": 2, "n_evaders": 1, "max_steps": 150}},
        "test": {"episodes": 10, "success_rate": 0.5, "mean_steps": 40.0, "exit_rate": 0.0},
        "train": {"episodes": 10},
    }
    folder = tmp_path / "old"
    (folder / "rows").mkdir(parents=True)
    (folder / "rows" / "abc-s0.json").write_text(json.dumps(row))
    (loaded,) = load_rows([folder])
    assert loaded["setting"] == "walled-halfplane"
    assert loaded["axes"]["delay"]["setting"] == "walled-halfplane"


def test_a_sweep_takes_a_list_of_settings_on_the_command_line(tiny, tmp_path):
    out = tmp_path / "sw"
    cli_main(["sweep", tiny, "--setting", "walled-paper,exit-paper", "--quiet", "--out", str(out)])
    settings = {json.loads(p.read_text())["setting"] for p in (out / "rows").glob("*.json")}
    assert settings == {"exit-paper", "walled-paper"}
    assert json.loads((out / "grid.json").read_text())["setting"] == "exit-paper,walled-paper"


def test_a_sweep_adopts_committed_rows_and_trains_only_what_they_lack(tiny, tmp_path):
    from analysis import aggregate

    first = tmp_path / "first"
    sweep.run_sweep([tiny], first, seeds=2, setting="walled", progress=False)
    rows = rows_of(first)
    assert len(rows) == 8
    committed = tmp_path / "rows.jsonl.gz"
    kept = sorted(rows)[:5]
    aggregate.write_rows(committed, [rows[k] for k in kept])  # as analysis/results/ holds them
    again = tmp_path / "again"
    summary = sweep.run_sweep(
        [tiny], again, seeds=2, setting="walled", progress=False, rows_from=[committed]
    )
    assert summary["new_rows"] == 3  # only the runs the committed rows lack
    got = rows_of(again)
    assert sorted(got) == sorted(rows)
    for name in kept:  # adopted as they were, not trained again
        assert got[name] == rows[name]
    # a row already there is never rewritten; rows of other grids or seeds are skipped
    foreign = dict(rows[kept[0]], cell_id="0" * 12)
    aggregate.write_rows(tmp_path / "other.jsonl.gz", [foreign, dict(rows[kept[1]], seed=7)])
    assert (
        sweep.adopt_rows(
            [tmp_path / "other.jsonl.gz"], grid.expand([tiny], "walled"), [0, 1], again / "rows"
        )
        == 0
    )
    # another sweep folder is a source too
    third = tmp_path / "third"
    summary = sweep.run_sweep(
        [tiny], third, seeds=2, setting="walled", progress=False, rows_from=[again]
    )
    assert summary["new_rows"] == 0 and rows_of(third) == got
    (tmp_path / "bad.jsonl.gz").write_text("not gzip")
    for source, match in (
        (tmp_path, "without rows/"),
        (tmp_path / "nope.gz", "no such file"),
        (tmp_path / "bad.jsonl.gz", "not a gzip file of JSON rows"),
    ):
        with pytest.raises(SystemExit, match=match):
            cli_main(
                [
                    "sweep",
                    tiny,
                    "--setting",
                    "walled",
                    "--rows-from",
                    str(source),
                    "--out",
                    str(again),
                ]
            )


def test_the_full_protocol_script_names_presets_that_exist_and_parses():
    import re
    import subprocess
    from pathlib import Path

    script = Path(__file__).parents[1] / "scripts" / "full_protocol.sh"
    assert subprocess.run(["bash", "-n", str(script)]).returncode == 0
    text = script.read_text()
    presets = set(re.findall(r"\b(delay_one_evader|delay_two_evaders|r0|radius|ratio)\b", text))
    assert presets == {"delay_one_evader", "delay_two_evaders", "r0", "radius", "ratio"}
    for name in presets:
        assert grid.expand([name], "walled-paper")
    # the second grid adopts the first one's rows: the same folder name
    assert '--rows-from "$OUT/fig9-$SETTING"' in text and '--out "$OUT/fig9-$SETTING"' in text


def test_a_chunk_another_live_process_trains_is_skipped_and_a_stale_lock_taken_over(
    tiny, tmp_path, capsys
):
    import os
    import socket
    import subprocess

    lock = tmp_path / "locks" / "c.lock"
    assert sweep.take_chunk_lock(lock) is None
    assert lock.read_text() == f"{socket.gethostname()} {os.getpid()}\n"
    assert sweep.take_chunk_lock(lock) is None  # this process's own lock
    other = subprocess.Popen(["sleep", "60"])
    try:
        lock.write_text(f"{socket.gethostname()} {other.pid}\n")
        assert sweep.take_chunk_lock(lock) == other.pid
        # a sweep leaves that chunk to its owner and trains the others
        out = tmp_path / "out"
        chunks = grid.chunks(grid.expand([tiny], "walled"), [0])
        assert len(chunks) == 2
        held = out / "checkpoints" / f"{chunks[0].chunk_id}.lock"
        held.parent.mkdir(parents=True)
        held.write_text(f"{socket.gethostname()} {other.pid}\n")
        summary = sweep.run_sweep([tiny], out, setting="walled", progress=False)
        assert summary["new_rows"] == len(chunks[1].members)
        assert (
            f"chunk {chunks[0].chunk_id} is being trained by process {other.pid}"
            in capsys.readouterr().err
        )
        assert held.exists() and not (out / "checkpoints" / f"{chunks[1].chunk_id}.lock").exists()
    finally:
        other.kill()
        other.wait()
    # its process gone, the lock is stale: taken over, and the chunk trained
    assert sweep.take_chunk_lock(held) is None
    held.unlink()
    assert sweep.run_sweep([tiny], out, setting="walled", progress=False)["new_rows"] == len(
        chunks[0].members
    )


def test_a_chunk_another_process_ended_while_this_one_waited_is_not_trained_again(
    tiny, tmp_path, monkeypatch, capsys
):
    """Two processes of one shard: the second skipped the chunk the first held, and when
    the first ended it and moved on to the next chunk on its list (made at its start),
    it took that chunk's free lock and trained all of its runs again, for nothing."""
    import shutil

    chunks = grid.chunks(grid.expand([tiny], "walled"), [0])
    assert len(chunks) == 2
    finished = tmp_path / "finished"
    sweep.run_sweep([tiny], finished, setting="walled", progress=False)
    out = tmp_path / "out"
    first = chunks[0]
    take, trained = sweep.take_chunk_lock, []

    def take_after_the_other_process_ended_it(lock):
        if lock.name == f"{first.chunk_id}.lock":  # the other process's rows land now
            (out / "rows").mkdir(parents=True, exist_ok=True)
            for c, seed in first.members:
                name = sweep.row_name(c.cell_id, seed)
                shutil.copy(finished / "rows" / name, out / "rows" / name)
        return take(lock)

    real_train = sweep.train_chunk

    def train_chunk(ch, *args, **kwargs):
        trained.append(ch.chunk_id)
        return real_train(ch, *args, **kwargs)

    monkeypatch.setattr(sweep, "take_chunk_lock", take_after_the_other_process_ended_it)
    monkeypatch.setattr(sweep, "train_chunk", train_chunk)
    summary = sweep.run_sweep([tiny], out, setting="walled", progress=False)
    assert trained == [chunks[1].chunk_id]
    assert summary["new_rows"] == len(chunks[1].members)
    assert f"chunk {first.chunk_id} was ended by another process" in capsys.readouterr().err
    assert not (out / "checkpoints" / f"{first.chunk_id}.lock").exists()
    for c, seed in first.members:  # the other process's rows, untouched
        name = sweep.row_name(c.cell_id, seed)
        assert (out / "rows" / name).read_bytes() == (finished / "rows" / name).read_bytes()


def test_an_option_and_a_set_item_that_disagree_are_refused_and_set_beats_quick():
    """`--episodes 5 --set train_episodes=10` trained 5 without a word; `--set run.seeds=[3]`
    was dropped for seeds 0..S-1; `--quick --set train_episodes=6` trained --quick's 4."""
    with pytest.raises(ValueError, match=r"--set run\.seeds=\[3\]: a sweep's seeds .* --seeds"):
        grid.expand(["delay"], "walled-paper", overrides=["run.seeds=[3]"])
    with pytest.raises(ValueError, match=r"--episodes 5 and --set train_episodes=10 set run\."):
        grid.expand(["delay"], "walled-paper", overrides=["train_episodes=10"], train_episodes=5)
    same = grid.expand(["delay"], "walled-paper", overrides=["train_episodes=5"], train_episodes=5)
    assert {c.run.train_episodes for c in same} == {5}
    quick = grid.expand(["delay"], "walled-paper", quick=True, overrides=["train_episodes=6"])
    assert {(c.run.train_episodes, c.run.test_episodes) for c in quick} == {
        (6, grid.QUICK["test_episodes"])
    }


# -- the local Ray instance listens on this machine only ------------------------------
RAY_DRIVER = """\
import json, os, sys
from crs_mujoco.experiments.sweep import _connect_ray

ray = _connect_ray(None)


@ray.remote(num_cpus=1)
def pid():
    return os.getpid()


print(json.dumps({"worker": ray.get(pid.remote())}), flush=True)
sys.stdin.readline()  # until the test has read the sockets
ray.shutdown()
"""


def _listening_sockets() -> dict[int, tuple[str, int]]:
    """socket inode -> (address, port) of every listening TCP socket (/proc/net/tcp*)."""
    import socket

    found = {}
    for name, family in (("tcp", socket.AF_INET), ("tcp6", socket.AF_INET6)):
        path = f"/proc/net/{name}"
        if not os.path.exists(path):
            continue
        with open(path) as f:
            for line in f.readlines()[1:]:
                fields = line.split()
                if fields[3] != "0A":  # LISTEN
                    continue
                address, port = fields[1].split(":")
                raw = bytes.fromhex(address)  # 32-bit words in host (little-endian) order
                raw = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
                found[int(fields[9])] = (socket.inet_ntop(family, raw), int(port, 16))
    return found


def _process_tree(root: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    parent = int(f.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
            children.setdefault(parent, []).append(int(entry))
    tree, todo = [], [root]
    while todo:
        pid = todo.pop()
        tree.append(pid)
        todo += children.get(pid, [])
    return tree


def _listening_of(pids: list[int]) -> list[tuple[str, str, int]]:
    """(process name, address, port) of the listening sockets the processes hold."""
    sockets, held = _listening_sockets(), []
    for pid in pids:
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
            with open(f"/proc/{pid}/comm") as f:
                name = f.read().strip()
        except OSError:
            continue
        for fd in fds:
            try:
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if link.startswith("socket:[") and int(link[8:-1]) in sockets:
                held.append((name, *sockets[int(link[8:-1])]))
    return sorted(set(held))


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="reads Linux's /proc")
def test_the_local_ray_instance_listens_on_the_loopback_interface_only():
    """The local Ray backend bound its GCS, raylet, object manager, workers and the
    driver to every interface ('::' / 0.0.0.0): anyone on the network could reach them.
    Every listening socket of the driver's process tree is now on the loopback one."""
    import ipaddress
    import subprocess
    import sys

    pytest.importorskip("ray")
    proc = subprocess.Popen(
        [sys.executable, "-c", RAY_DRIVER],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        json.loads(proc.stdout.readline())  # a worker has run a task
        held = _listening_of(_process_tree(proc.pid))
    finally:
        proc.communicate("\n", timeout=120)
    names = {name for name, _, _ in held}
    assert {"gcs_server", "raylet"} <= names, held
    public = [h for h in held if not ipaddress.ip_address(h[1].removeprefix("::ffff:")).is_loopback]
    assert not public, f"listening beyond this machine: {public}"
