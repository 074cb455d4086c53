"""Bad input and faults: nothing lost, nothing silently wrong, no tracebacks.

Each test names one defect and asserts the behaviour a careful user expects: either a
clear one-line `error: ...` naming the field, path or value and what is allowed (no
traceback), or the correct result. Everything is driven through the command line
(`crs_mujoco.cli.main`, or a subprocess where a process is needed) on tiny runs: a
20 x 20 walled arena, episodes of at most 20 steps, 2 + 2 episodes.
Killing real trainings and sweeps is in `test_kill_resume.py`.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import struct
import subprocess
from pathlib import Path

import pytest
import torch
from cli_helpers import command, environment, error_of
from tiny import TINY, TINY_ROLLOUT, TINY_TRAIN, tiny_grid

from crs_mujoco.cli import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")


# -- helpers --------------------------------------------------------------------------
def without_set(argv: list[str], item: str) -> list[str]:
    """`argv` without its `--set item` (to set that field to another value: two values
    for one field are refused)."""
    at = argv.index(item)
    assert argv[at - 1] == "--set", argv
    return argv[: at - 1] + argv[at + 1 :]


def assert_clear(message: str, *needles) -> None:
    """One line, `error: ...`, naming every needle."""
    assert "\n" not in message.strip(), f"not one line: {message!r}"
    assert message.startswith("error: "), message
    assert "Traceback" not in message
    for needle in needles:
        assert str(needle) in message, f"{needle!r} is not named in {message!r}"


def status_of(argv: list[str], capsys) -> tuple[int, str]:
    """(exit status, stdout + message) of a command that may return or exit."""
    capsys.readouterr()
    try:
        status, message = main([str(a) for a in argv]), ""
    except SystemExit as stop:
        status = stop.code if isinstance(stop.code, int) else 1
        message = "" if isinstance(stop.code, int) else str(stop.code)
    return int(status or 0), capsys.readouterr().out + message


def cli(*args, timeout: float = 120, **kwargs) -> subprocess.CompletedProcess:
    """The command in a process of its own."""
    return subprocess.run(
        command(*args), capture_output=True, text=True, timeout=timeout, env=environment(), **kwargs
    )


def strict_json(text: str):
    """json.loads that refuses NaN and Infinity (which are not JSON)."""

    def refuse(name):
        raise ValueError(f"{name} is not valid JSON")

    return json.loads(text, parse_constant=refuse)


def files_of(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def mcap_records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, start of content, end of content) of every record of an MCAP file."""
    out, at = [], 8  # after the magic
    while at < len(data) - 8:
        opcode, length = data[at], struct.unpack_from("<Q", data, at + 1)[0]
        out.append((opcode, at + 9, at + 9 + length))
        at += 9 + length
    return out


# -- fixtures -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A finished tiny run with both test episodes logged. Read only: copy it to change it."""
    out = tmp_path_factory.mktemp("trained") / "run"
    main([*TINY_TRAIN, "--log-episodes", "test:all", "--out", str(out)])
    return out


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("grid") / "grid.toml"
    path.write_text(tiny_grid())
    return path


def sweep_argv(grid: Path, out: Path, *extra) -> list[str]:
    return ["sweep", str(grid), "--setting", "walled", "--quiet", *extra, "--out", str(out)]


@pytest.fixture(scope="module")
def swept(grid, tmp_path_factory) -> Path:
    """A finished tiny sweep (two rows). Read only."""
    out = tmp_path_factory.mktemp("swept") / "sweep"
    main(sweep_argv(grid, out))
    assert len(list((out / "rows").glob("*.json"))) == 2
    return out


def rows_of(out: Path) -> dict[str, dict]:
    return {p.name: strict_json(p.read_text()) for p in sorted((out / "rows").glob("*.json"))}


# == Data loss ========================================================================
@pytest.mark.parametrize("command", ["eval", "rollout"])
def test_eval_and_rollout_out_into_a_training_run_are_refused(command, run_copy):
    """eval/rollout --out RUN overwrote the run's config.json, episodes.csv and summary.json.

    Chosen behaviour: a folder holding a training run (its checkpoint.pt / policy.pt) is
    refused with a one-line error naming it; the run is untouched and its own train
    command still resumes it.
    """
    before = files_of(run_copy)
    argv = (["eval", "--run", run_copy, "--quiet"] if command == "eval" else list(TINY_ROLLOUT)) + [
        "--out",
        run_copy,
    ]
    assert_clear(error_of(argv), run_copy)
    assert files_of(run_copy) == before
    assert main([*TINY_TRAIN, "--log-episodes", "test:all", "--out", str(run_copy)]) == run_copy


@pytest.fixture(scope="module")
def analysed(swept, tmp_path_factory) -> Path:
    """An analysis of the tiny sweep (no figures). Read only."""
    from analysis import aggregate

    out = tmp_path_factory.mktemp("analysed") / "analysis"
    aggregate.analyze([swept], out, replicates=100, figures=False)
    return out


FOREIGN = [
    ("train", "sweep"),
    ("train", "analysis"),
    ("sweep", "train"),
    ("sweep", "analysis"),
    ("analysis", "train"),
    ("analysis", "sweep"),
    ("eval", "sweep"),
    ("eval", "analysis"),
    ("rollout", "sweep"),
    ("rollout", "analysis"),
]


@pytest.mark.parametrize(("command", "folder"), FOREIGN)
def test_a_command_out_into_another_commands_folder_is_refused(
    command, folder, trained, swept, analysed, grid, tmp_path
):
    """train --out SWEEP wrote a run's files among a sweep's rows, sweep --out RUN wrote
    rows/ and grid.json into a training run, an analysis went into either: one folder
    then held two commands' results, and the next command read the wrong ones.

    Chosen behaviour: a folder another command made (a training run's checkpoint.pt /
    policy.pt, a sweep's grid.json, an analysis's verdicts.json) is refused with a
    one-line error naming the folder and what it holds; nothing in it changes.
    """
    out = tmp_path / folder
    shutil.copytree({"train": trained, "sweep": swept, "analysis": analysed}[folder], out)
    before = files_of(out)
    holds = {"train": "a training run", "sweep": "a sweep", "analysis": "an analysis"}[folder]
    if command == "analysis":
        from analysis import aggregate

        with pytest.raises(SystemExit) as stop:
            aggregate.main([str(swept), "--out", str(out), "--bootstrap", "100", "--no-figures"])
        message = str(stop.value.code)
    else:
        argv = {
            "train": [*TINY_TRAIN, "--out", out],
            "sweep": sweep_argv(grid, out),
            "eval": ["eval", "--run", trained, "--quiet", "--out", out],
            "rollout": [*TINY_ROLLOUT, "--out", out],
        }[command]
        message = error_of(argv)
    assert_clear(message, out, holds, "choose another --out")
    assert files_of(out) == before


def test_eval_and_rollout_never_overwrite_other_results(trained, tmp_path):
    """eval --out E with other options, or a rollout into E, overwrote E's config.json,
    episodes.csv and summary.json without a word: the first results were lost.

    Chosen behaviour: a folder holding other results (its config.json differs from what
    the command would write, provenance aside) is refused, naming the first difference;
    the same command again rewrites its same results."""
    out = tmp_path / "eval"
    evaluate = ["eval", "--run", trained, "--quiet", "--out", out]
    assert main([*map(str, evaluate), "--pursuer-policy", "random"]) is not None
    before = files_of(out)
    message = error_of([*evaluate, "--pursuer-policy", "rule"])
    assert_clear(
        message, out, "pursuer_policy: 'random' there, 'rule' here", "choose another --out"
    )
    assert_clear(error_of([*TINY_ROLLOUT, "--out", out]), out, "would overwrite")
    assert files_of(out) == before
    main([*map(str, evaluate), "--pursuer-policy", "random"])  # the same eval again
    assert files_of(out)["summary.json"] == before["summary.json"]
    rolled = tmp_path / "rollout"
    main([*TINY_ROLLOUT, "--out", str(rolled)])
    main([*TINY_ROLLOUT, "--out", str(rolled)])  # the same rollout again
    kept = files_of(rolled)
    more = [*TINY_ROLLOUT, "--out", rolled]
    more[more.index("--episodes") + 1] = "3"
    assert_clear(error_of(more), rolled, "episodes: 2 there, 3 here")
    assert files_of(rolled) == kept


@pytest.mark.parametrize("damage", ["empty", "truncated"])
def test_a_damaged_sweep_row_is_trained_again(damage, swept, grid, tmp_path, capsys):
    """A damaged sweep row (empty or truncated file) counted as done and was never retrained."""
    out = tmp_path / "sweep"
    shutil.copytree(swept, out)
    original = rows_of(swept)
    name = sorted(original)[0]
    row = out / "rows" / name
    row.write_text("" if damage == "empty" else row.read_text()[: len(row.read_text()) // 2])
    capsys.readouterr()
    main(sweep_argv(grid, out))
    said = capsys.readouterr()
    redone = rows_of(out)  # every row parses
    from crs_mujoco.experiments.sweep import result_part

    assert sorted(redone) == sorted(original)
    assert result_part(redone[name]) == result_part(original[name])
    assert str(row) in said.out + said.err, "the damaged row is not reported"


# == Silently wrong ===================================================================
def _tamper_attachment(data: bytearray) -> None:
    """Flip the last data byte of the first attachment (its CRC no longer matches)."""
    opcode, start, end = next(r for r in mcap_records(bytes(data)) if r[0] == 0x09)
    data[end - 5] ^= 0x01


def _tamper_summary(data: bytearray) -> None:
    """Change the statistics' message start time (the summary CRC no longer matches)."""
    opcode, start, end = next(r for r in mcap_records(bytes(data)) if r[0] == 0x0B)
    data[start + 26] ^= 0x01  # message_count u64, 2+4+4+4+4 counts, then message_start_time


@pytest.mark.parametrize(
    "tamper", [_tamper_attachment, _tamper_summary], ids=["attachment", "summary"]
)
def test_replay_verify_fails_a_log_whose_crc_no_longer_matches(tamper, trained, tmp_path, capsys):
    """replay --verify passed logs whose attachment or summary CRCs no longer match."""
    source = sorted((trained / "logs").rglob("*.mcap"))[0]
    data = bytearray(source.read_bytes())
    tamper(data)
    path = tmp_path / "tampered.mcap"
    path.write_bytes(bytes(data))
    status, text = status_of(["replay", path, "--verify"], capsys)
    assert status == 1, text
    assert str(path) in text and "crc" in text.lower(), text


def test_replay_dir_verify_checks_every_file(trained, tmp_path, capsys):
    """replay DIR --verify stopped at the first unreadable file and left the rest unchecked.

    Chosen behaviour: every file is checked, each unreadable one is reported by path,
    and the exit status is 1.
    """
    logs = tmp_path / "logs"
    logs.mkdir()
    good = sorted((trained / "logs").rglob("*.mcap"))
    assert len(good) == 2
    shutil.copy(good[0], logs / "b-good.mcap")
    shutil.copy(good[1], logs / "d-good.mcap")
    (logs / "a-broken.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(100))
    (logs / "c-empty.mcap").write_bytes(b"")
    status, text = status_of(["replay", logs, "--verify"], capsys)
    assert status == 1, text
    assert str(logs / "a-broken.mcap") in text and str(logs / "c-empty.mcap") in text, text
    assert text.count("match exactly") == 2, text


@pytest.mark.parametrize("fps", ["0", "-1", "nan"])
def test_render_fps_must_be_positive(fps, trained, tmp_path):
    """render --fps 0 wrote a 16 fps video and then failed."""
    video = tmp_path / "v.mp4"
    message = error_of(["render", "--run", trained, "--size", "64", "--fps", fps, "--out", video])
    assert_clear(message, "--fps", fps)
    assert not video.exists()


@pytest.mark.parametrize("index", ["1", "-1"])
def test_render_run_index_out_of_range_is_named_before_playing(index, trained, tmp_path):
    """render --run-index 1 of a one-run folder played every episode first and then said
    'played no episode (the run has fewer runs?)'; -1 did the same."""
    video = tmp_path / "v.mp4"
    argv = ["render", "--run", trained, "--run-index", index, "--size", "64", "--out", video]
    message = error_of(argv)
    assert_clear(message, f"--run-index={index}", trained, "1 run(s)", "indices 0-0")
    assert not video.exists()


def test_replay_video_fps_must_be_positive(trained, tmp_path):
    """replay --video --fps 0 shares render's fault."""
    log = sorted((trained / "logs").rglob("*.mcap"))[0]
    video = tmp_path / "v.mp4"
    message = error_of(["replay", log, "--video", video, "--size", "64", "--fps", "0"])
    assert_clear(message, "--fps", "0")
    assert not video.exists()


@pytest.mark.parametrize("minutes", ["-1", "nan"])
def test_checkpoint_minutes_must_be_a_non_negative_number(minutes, grid, tmp_path):
    """sweep --checkpoint-minutes -1 or nan was accepted."""
    out = tmp_path / "sweep"
    message = error_of(sweep_argv(grid, out, "--checkpoint-minutes", minutes))
    assert_clear(message, "--checkpoint-minutes", minutes)
    assert not (out / "rows").exists()


@pytest.mark.parametrize("num_envs", ["0", "-2"])
def test_rollout_num_envs_must_be_at_least_one(num_envs, tmp_path):
    """rollout --num-envs 0 ran with one env and recorded 0 in config.json."""
    out = tmp_path / "ro"
    message = error_of([*TINY_ROLLOUT, "--num-envs", num_envs, "--out", out])
    assert_clear(message, "--num-envs", num_envs, ">= 1")
    assert not out.exists()


@pytest.mark.parametrize("command", ["train", "eval"])
def test_log_runs_out_of_range_is_an_error(command, trained, tmp_path):
    """--log-runs beyond the run's runs logged nothing without a word.

    Chosen behaviour: an error naming --log-runs, the index and the runs there are
    (one run here: index 0), before anything is trained or written.
    """
    out = tmp_path / "out"
    select = ["--log-episodes", "test:all", "--log-runs", "5", "--out", out]
    evaluate = ["eval", "--run", trained, "--quiet", *select]
    argv = [*TINY_TRAIN, *select] if command == "train" else evaluate
    message = error_of(argv)
    assert_clear(message, "--log-runs", "5", "0")
    assert not (out / "config.json").exists()


def test_train_without_episodes_writes_valid_json(tmp_path, capsys):
    """train --episodes 0 --test-episodes 0 wrote NaN into summary.json (not valid JSON)."""
    out = tmp_path / "run"
    capsys.readouterr()
    main(["train", *TINY, "--episodes", "0", "--test-episodes", "0", "--out", str(out)])
    text = capsys.readouterr().out
    summary = strict_json((out / "summary.json").read_text())
    assert summary["episodes"] == 0
    assert not re.search(r"\bnan\b", text, re.IGNORECASE), text


def test_training_metrics_are_not_printed_as_test_metrics(tmp_path, capsys):
    """With --test-episodes 0 the training metrics were printed under the test headings."""
    out = tmp_path / "run"
    capsys.readouterr()
    main(["train", *TINY, "--episodes", "2", "--test-episodes", "0", "--out", str(out)])
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("training ")
    block = "\n".join(line for line in lines[1:] if not line.startswith(("wrote", "episode logs")))
    assert "success rate" not in block or re.search(r"\btrain", block), (
        f"metrics of the training phase are not labelled as such:\n{block}"
    )
    assert strict_json((out / "summary.json").read_text())["phase"] == "train"


# == Tracebacks =======================================================================
OUT_COMMANDS = ("train", "eval", "rollout", "sweep", "render", "replay --json", "replay --video")


def out_command(command: str, out: Path, run: Path, log: Path, grid: Path) -> list:
    return {
        "train": [*TINY_TRAIN, "--out", out],
        "eval": ["eval", "--run", run, "--quiet", "--out", out],
        "rollout": [*TINY_ROLLOUT, "--out", out],
        "sweep": sweep_argv(grid, out),
        "render": ["render", "--run", run, "--size", "64", "--out", out],
        "replay --json": ["replay", log, "--json", out],
        "replay --video": ["replay", log, "--size", "64", "--video", out],
    }[command]


@pytest.mark.parametrize(
    "command, where",
    [(c, "a file") for c in OUT_COMMANDS[:4]] + [(c, "below a file") for c in OUT_COMMANDS],
)
def test_an_output_path_that_cannot_be_written_is_a_clear_error(
    command, where, trained, grid, tmp_path
):
    """--out that is a file or not writable was a traceback (every command).

    The tests run as root here, so "not writable" is a path below a regular file.
    """
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    out = blocker if where == "a file" else blocker / "out"
    log = sorted((trained / "logs").rglob("*.mcap"))[0]
    assert_clear(error_of(out_command(command, out, trained, log, grid)), blocker)
    assert blocker.read_text() == "not a folder"


def _damage(path: Path, how: str) -> None:
    data = path.read_bytes()
    path.write_bytes(
        {"empty": b"", "random": os.urandom(512), "truncated": data[: len(data) // 2]}[how]
    )


@pytest.mark.parametrize("how", ["empty", "random", "truncated"])
@pytest.mark.parametrize("name", ["checkpoint.pt", "policy.pt"])
def test_a_damaged_checkpoint_or_policy_is_a_clear_error(name, how, run_copy):
    """An empty, random or truncated checkpoint.pt / policy.pt was a traceback."""
    _damage(run_copy / name, how)
    resume = [*TINY_TRAIN, "--out", run_copy]
    argv = resume if name == "checkpoint.pt" else ["eval", "--run", run_copy]
    assert_clear(error_of([*argv, "--quiet"]), run_copy / name)


@pytest.mark.parametrize("how", ["empty", "random", "truncated"])
def test_a_damaged_chunk_checkpoint_does_not_wedge_the_sweep(how, swept, grid, tmp_path, capsys):
    """An empty, random or truncated sweep chunk checkpoint was a traceback, and a truncated
    one wedged the sweep until it was deleted by hand.

    Chosen behaviour: the damaged checkpoint is reported by path and set aside, the
    chunk is trained from its start, and the rows are those of an uninterrupted sweep.
    """
    out = tmp_path / "sweep"
    shutil.copytree(swept, out)
    original = rows_of(swept)
    chunk_id = next(iter(original.values()))["chunk"]["id"]
    for row in (out / "rows").glob("*.json"):
        row.unlink()
    ckpt = out / "checkpoints" / f"{chunk_id}.pt"
    ckpt.parent.mkdir(exist_ok=True)
    torch.save({"members": [], "state": {"weights": torch.zeros(256)}}, ckpt)
    _damage(ckpt, how)
    capsys.readouterr()
    try:
        main(sweep_argv(grid, out))
    except Exception as err:
        pytest.fail(f"traceback: {type(err).__name__}: {err}"[:600])
    said = capsys.readouterr()
    assert str(ckpt) in said.out + said.err, "the damaged checkpoint is not reported"
    from crs_mujoco.experiments.sweep import result_part

    redone = rows_of(out)
    assert sorted(redone) == sorted(original)
    assert all(result_part(redone[n]) == result_part(original[n]) for n in original)


@pytest.mark.parametrize("folder", ["rollout", "empty config"])
def test_eval_of_a_folder_that_is_not_a_training_run_is_a_clear_error(folder, tmp_path):
    """eval --run on a rollout folder or a config.json of {} was `KeyError: 'run'`."""
    run = tmp_path / "not-a-run"
    if folder == "rollout":
        main([*TINY_ROLLOUT, "--out", str(run)])
    else:
        run.mkdir()
        (run / "config.json").write_text("{}")
    assert_clear(error_of(["eval", "--run", run, "--quiet"]), run)


def test_rollout_negative_seed_is_a_clear_error():
    """rollout --seed -1 was a traceback."""
    assert_clear(error_of([*TINY_ROLLOUT, "--seed", "-1"]), "--seed", "-1", ">= 0")


def _limit_memory() -> None:
    import resource

    cap = 1536 << 20  # 1.5 GiB of address space; a tiny rollout needs about 400 MiB
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))


@pytest.mark.parametrize("scenario", [1, 2])
def test_large_radii_cost_memory_of_the_arena_not_of_the_radii(scenario):
    """--set rc=3000 --set rd=6000 exhausted memory (the start-band check is O(rd^2)).

    Run under a 1.5 GiB address-space limit, so that today's code fails with a
    MemoryError instead of taking the machine's memory. Scenario 1 (within rc of the
    evader: anywhere in a 20 x 20 arena) plays; scenario 2 (between rc and rd: no cell)
    is the usual clear refusal.
    """
    radii = ["--set", "rc=3000", "--set", "rd=6000", "--set", f"scenario={scenario}"]
    done = cli(*TINY_ROLLOUT, "--num-envs", "1", *radii, timeout=60, preexec_fn=_limit_memory)
    assert "Traceback" not in done.stderr, done.stderr[-2000:]
    if scenario == 1:
        assert done.returncode == 0, done.stderr[-2000:]
    else:
        assert done.returncode != 0
        assert_clear(done.stderr.strip(), "scenario 2 cannot be placed")


@pytest.mark.skipif(torch.cuda.is_available(), reason="torch sees a CUDA device")
def test_device_cuda_without_a_gpu_is_a_clear_error(tmp_path):
    """train --device cuda without a GPU was a traceback."""
    out = tmp_path / "run"
    assert_clear(error_of([*TINY_TRAIN, "--device", "cuda", "--out", out]), "cuda")
    assert not (out / "config.json").exists()


@pytest.mark.parametrize(
    "options, needles",
    [
        (["--size", "0"], ["--size", "0"]),
        (["--size", "100000"], ["--size", "100000"]),
        (["--video", "FOLDER"], ["FOLDER"]),
    ],
    ids=["size-0", "size-100000", "video-folder"],
)
def test_bad_replay_video_options_are_a_clear_error(options, needles, trained, tmp_path):
    """replay --size 0, --size 100000 and --video <a folder> were tracebacks."""
    folder = tmp_path / "videos"
    folder.mkdir()
    log = sorted((trained / "logs").rglob("*.mcap"))[0]
    fill = lambda s: str(folder) if s == "FOLDER" else s  # noqa: E731
    argv = ["replay", log, "--video", tmp_path / "v.mp4", "--size", "64"]
    message = error_of([*argv, *map(fill, options)])
    assert_clear(message, *map(fill, needles))
    assert list(folder.iterdir()) == [] and not (tmp_path / "v.mp4").exists()


# == Unclear ==========================================================================
@pytest.mark.parametrize(
    "override, needles",
    [("env.arena_size=0", ["arena_size", "0"]), ("dqn.hidden=64", ["hidden", "64"])],
)
def test_a_value_of_the_wrong_type_names_its_field(override, needles, tmp_path):
    """arena_size=0 and hidden=64 said "'int' object is not iterable"."""
    message = error_of([*TINY_TRAIN, "--set", override, "--out", tmp_path / "run"])
    assert "not iterable" not in message
    assert_clear(message, *needles)


@pytest.mark.parametrize("command", ["train", "eval", "sweep"])
def test_a_corrupt_config_or_grid_file_is_reported_with_its_path(
    command, run_copy, swept, grid, tmp_path
):
    """A corrupt config.json or grid.json was reported without its path."""
    if command == "sweep":
        out = tmp_path / "sweep"
        shutil.copytree(swept, out)
        path, argv = out / "grid.json", sweep_argv(grid, out)
    else:
        path = run_copy / "config.json"
        resume = [*TINY_TRAIN, "--out", run_copy]
        argv = resume if command == "train" else ["eval", "--run", run_copy]
    path.write_text('{"run": {oops')
    assert_clear(error_of([*argv, "--quiet"]), path)


@pytest.mark.parametrize(
    "options, field",
    [(["--episodes", "3"], "train_episodes"), (["--set", "dqn.gamma=0.9"], "gamma")],
)
def test_the_refusal_of_another_configuration_names_the_fields_that_differ(
    options, field, run_copy
):
    """Refusing a different configuration did not name the fields that differ."""
    message = error_of([*TINY_TRAIN, *options, "--out", run_copy])
    assert_clear(message, "different configuration", field)


def test_a_huge_arena_fails_before_anything_is_written(tmp_path):
    """A huge arena failed only after config.json was written (and in two lines).

    It may train, or be refused by a one-line error naming arena_size; a refusal writes
    nothing.
    """
    out = tmp_path / "run"
    try:
        huge = ["--set", "env.arena_size=[100000,100000]"]
        main([*without_set(TINY_TRAIN, "env.arena_size=[20,20]"), *huge, "--out", str(out)])
    except SystemExit as stop:
        assert_clear(str(stop.code), "arena_size")
        assert not (out / "config.json").exists()


def test_an_arena_of_170_cells_or_more_plays(tmp_path):
    """Any arena with a side of 170 cells or more failed: "fovy too large in camera 'top'"
    (found with the huge-arena case: the limit is far below "huge")."""
    try:
        main([*without_set(TINY_ROLLOUT, "arena_size=[20,20]"), "--set", "arena_size=[170,170]"])
    except Exception as err:
        pytest.fail(f"{type(err).__name__}: {err}"[:400])


def test_helpers_detect_what_they_should():
    """The strict JSON parse refuses NaN, and the clarity check refuses two lines."""
    with pytest.raises(ValueError):
        strict_json('{"x": NaN}')
    with pytest.raises(AssertionError):
        assert_clear("error: one\ntwo")
    assert math.isfinite(strict_json('{"x": 1.5}')["x"])
