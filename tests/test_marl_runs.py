"""`crs-mujoco train --pursuer-policy mappo` and the rest: BenchMARL's algorithms through
the harness of CRS-DQN runs (docs/marl.md: the harness).

Runs in `.venv-benchmarl` (scripts/test.sh runs it there after the main suite; any other
env without BenchMARL skips it, saying why). The main env's side of these runs (a policy
file played without BenchMARL, the one-line refusal) is tests/test_actor_policy.py; here
the main env's python is also called on the folders made here, where it is installed.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parent.parent
REQUIRED = (
    os.environ.get("CRS_BENCHMARL_REQUIRED") == "1" or Path(sys.prefix).name == ".venv-benchmarl"
)
if not REQUIRED:
    pytest.importorskip(
        "benchmarl",
        reason="benchmarl is not installed in this env: these tests run in .venv-benchmarl "
        "(bash scripts/test.sh runs them there; docs/marl.md)",
    )

from cli_helpers import environment, error_of, start  # noqa: E402
from test_kill_resume import DEADLINE_S, run_to_end, wait_until  # noqa: E402

import crs_mujoco.benchmarl as cb  # noqa: E402
from crs_mujoco.cli import main  # noqa: E402
from crs_mujoco.experiments import checkpoints, presets  # noqa: E402
from crs_mujoco.experiments.marl import MarlTraining, MemberTraining  # noqa: E402
from crs_mujoco.learn.actor import ACTIVATIONS, ActorLearner  # noqa: E402
from crs_mujoco.learn.run import MARL_POLICIES  # noqa: E402
from crs_mujoco.record.mcap.reader import read_log  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

PRESET = """\
[env]
boundary = "wall"
pursuer_mask = "halfplane"
evader_mask = "halfplane"
arena_size = [20, 20]
max_steps = 20

[dqn]
learning_starts = 10
hidden = [16]
batch_size = 8
eps_decay_episodes = 4

[marl]
frames = {frames}

[marl.experiment]
on_policy_collected_frames_per_batch = 120
off_policy_collected_frames_per_batch = 120
on_policy_n_envs_per_worker = 4
off_policy_n_envs_per_worker = 4
on_policy_n_minibatch_iters = 1
on_policy_minibatch_size = 60
off_policy_n_optimizer_steps = 2
off_policy_train_batch_size = 32

[marl.model]
num_cells = [16, 16]

[run]
pursuer_policy = "mappo"
evader_policy = "rule"
train_episodes = 6
test_episodes = 3
seeds = [0, 1]
device = "cpu"
torch_threads = 1
checkpoint_every = 3
"""
"""A walled 20 x 20 arena, episodes of at most 20 steps; BenchMARL's batches of 120
frames in 4 envs, a tiny MLP; `frames` env steps per run, 2 seeds, 3 test episodes each."""
MAIN_PYTHON = ROOT / ".venv" / "bin" / "python"


def preset(tmp: Path, frames: int = 480) -> Path:
    path = tmp / f"tiny-marl-{frames}.toml"
    path.write_text(PRESET.format(frames=frames))
    return path


def train(out: Path, *options) -> Path:
    return main(
        ["train", "--quiet", "--log-episodes", "test:all", *map(str, options), "--out", str(out)]
    )


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    return preset(tmp_path_factory.mktemp("preset"))


@pytest.fixture(scope="module")
def mappo_run(tiny, tmp_path_factory) -> Path:
    return train(tmp_path_factory.mktemp("mappo") / "run", "--preset", tiny)


@pytest.fixture(scope="module")
def qmix_run(tiny, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("qmix") / "run"
    return train(out, "--preset", tiny, "--pursuer-policy", "qmix")


@pytest.fixture(scope="module")
def dqn_run(tiny, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dqn") / "run"
    return train(out, "--preset", tiny, "--pursuer-policy", "crs-dqn")


def rows(path: Path) -> list[dict]:
    import csv

    with path.open(newline="") as f:
        return list(csv.DictReader(f))


# -- the run folder --------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["mappo_run", "qmix_run"])
def test_a_benchmarl_run_writes_a_crs_dqn_runs_folder(name, request, dqn_run):
    out = request.getfixturevalue(name)
    algorithm = name.removesuffix("_run")
    config = json.loads((out / "config.json").read_text())
    assert config["run"]["pursuer_policy"] == algorithm
    # policy.pt: plain data, read by torch's weights_only unpickler without any allow-list
    stored = torch.load(out / "policy.pt", weights_only=True)
    actors = stored["networks"]["pursuer"]["actors"]
    assert stored["networks"]["pursuer"]["format"] == "mlp-actor" and len(actors) == 2
    assert actors[0]["algorithm"] == algorithm and actors[0]["activation"] == "tanh"
    torch.load(out / "checkpoint.pt", weights_only=True)
    # episodes.csv: a CRS-DQN run's columns, the training episodes then the test episodes
    mine, theirs = rows(out / "episodes.csv"), rows(dqn_run / "episodes.csv")
    assert list(mine[0]) == list(theirs[0])
    train = [r for r in mine if r["phase"] == "train"]
    test = [r for r in mine if r["phase"] == "test"]
    assert mine == train + test and {r["seed"] for r in train} == {"0", "1"}
    assert len(test) == 2 * 3
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == 6 and summary["phase"] == "test"
    assert set(summary["crossplay"]) == {"learned-vs-rule", "learned-vs-random"}
    training = summary["training"]
    assert training["algorithms"] == {"pursuer": algorithm}
    assert training["budget_env_steps"] == 480 and training["env_steps"] == [480, 480]
    assert training["episodes"] == [sum(r["seed"] == s for r in train) for s in ("0", "1")]
    # every training episode ended within the budget: their steps sum to at most it
    for s in ("0", "1"):
        assert sum(int(r["length"]) for r in train if r["seed"] == s) <= 480
    if algorithm == "qmix":  # ε-greedy: its ε is recorded, falling
        eps = [float(r["epsilon"]) for r in train if r["seed"] == "0"]
        assert eps[0] == pytest.approx(0.8) and eps[-1] < eps[0]
    else:  # a policy that samples has no ε
        assert all(r["epsilon"] == "nan" for r in train)


def test_the_test_episodes_are_a_crs_dqn_runs(mappo_run, qmix_run, dqn_run):
    """The same seed streams and starts, episode by episode (the runs' MCAP logs)."""

    def starts(run: Path) -> dict:
        out = {}
        for path in sorted((run / "logs" / "test").glob("*.mcap")):
            for trace in read_log(path).traces:
                frame = trace.frames[0]
                key = (trace.labels["run"], trace.episode)
                out[key] = (
                    trace.seed_entropy,
                    trace.seed_key,
                    frame.pursuer_pos.tolist(),
                    frame.evader_pos.tolist(),
                )
        return out

    want = starts(dqn_run)
    assert len(want) == 6
    assert starts(mappo_run) == want
    assert starts(qmix_run) == want


def test_the_main_env_evaluates_renders_and_verifies_it(mappo_run, tmp_path):
    if not MAIN_PYTHON.is_file():
        pytest.skip(f"no main env at {MAIN_PYTHON} (bash scripts/setup.sh makes it)")
    env = environment()

    def crs(*args) -> str:
        done = subprocess.run(
            [str(MAIN_PYTHON), "-m", "crs_mujoco.cli", *map(str, args)],
            capture_output=True,
            text=True,
            env=env,
            timeout=DEADLINE_S,
        )
        assert done.returncode == 0, done.stderr[-2000:]
        return done.stdout

    crs("eval", "--run", mappo_run, "--quiet", "--out", tmp_path / "eval")
    again = json.loads((tmp_path / "eval" / "summary.json").read_text())
    trained = json.loads((mappo_run / "summary.json").read_text())
    for entry in trained["per_run"]:
        entry.pop("crossplay")  # the training's summary has the cross-play games too
    keys = ("episodes", "success_rate", "mean_steps", "per_run")
    assert {k: again[k] for k in keys} == {k: trained[k] for k in keys}
    logs = sorted((mappo_run / "logs").rglob("*.mcap"))
    assert "match exactly" in crs("replay", *logs, "--verify")
    crs("render", "--run", mappo_run, "--out", tmp_path / "one.mp4", "--quiet")
    assert (tmp_path / "one.mp4").stat().st_size > 0


def test_both_sides_learn_in_one_experiment(tiny, tmp_path):
    out = train(tmp_path / "run", "--preset", tiny, "--evader-policy", "ippo", "--seeds", "1")
    networks = torch.load(out / "policy.pt", weights_only=True)["networks"]
    assert {s: n["actors"][0]["algorithm"] for s, n in networks.items()} == {
        "pursuer": "mappo",
        "evader": "ippo",
    }
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["crossplay"]) == {
        "learned-vs-rule",
        "rule-vs-learned",
        "learned-vs-random",
        "random-vs-learned",
    }


def test_an_ensembles_ppo_advantages_use_the_trained_critic(tiny):
    """BenchMARL 1.5.2's ensemble hands MAPPO's `process_batch` a loss of its own, whose
    critic no optimiser updates; `cb.experiment` gives it the experiment's
    (`share_ensemble_losses`)."""
    run = presets.build_run(presets.load_preset(str(tiny)))
    run = dataclasses.replace(run, evader_policy="ippo", seeds=(0,))
    member = MemberTraining(run, lambda columns: None)
    try:
        exp = member.experiment
        for group, algorithm in exp.algorithm.algorithms_map.items():
            assert algorithm.get_loss_and_updater(group)[0] is exp.losses[group]
    finally:
        member.close()


# -- the actor and the training loop ---------------------------------------------------------


def test_the_activations_are_one_list():
    assert set(cb.ACTIVATION_CLASSES.values()) == set(ACTIVATIONS)


@pytest.mark.parametrize("algorithm", MARL_POLICIES)
def test_the_stored_actor_picks_what_benchmarls_deterministic_policy_picks(tiny, algorithm):
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    run = presets.build_run(presets.load_preset(str(tiny)))
    run = dataclasses.replace(run, pursuer_policy=algorithm, seeds=(0,))
    member = MemberTraining(run, lambda columns: None)
    try:
        member.iteration()
        exp = member.experiment
        batch = next(iter(exp.collector))  # observations the trained policy acts on
        policy = exp.algorithm.get_policy_for_loss("pursuer")
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            picked = policy(batch.clone())["pursuer", "action"]
        actor = cb.actor_state(exp, "pursuer")
    finally:
        member.close()
    obs = batch["pursuer", "observation"].reshape(-1, 2, batch["pursuer", "observation"].shape[-1])
    mask = batch["pursuer", "action_mask"].reshape(-1, 2, 9)
    learner = ActorLearner(algorithm, [obs.shape[-1]], [2], 9, torch.device("cpu"))
    learner.load_policy_state({"format": "mlp-actor", "actors": [actor]})
    mine = learner.moves_of(0, obs.numpy(), mask.numpy())
    assert mine.tolist() == picked.reshape(-1, 2).tolist()
    assert mask.gather(-1, torch.from_numpy(mine)[..., None]).all()


@pytest.mark.parametrize("algorithm", ["mappo", "qmix"])
def test_the_harness_iterates_as_benchmarls_own_loop(tiny, algorithm):
    """`MemberTraining.iteration` is BenchMARL 1.5.2's `_collection_loop` body: the same
    weights as `Experiment.run()` after the same budget."""
    run = presets.build_run(presets.load_preset(str(tiny)))
    run = dataclasses.replace(run, pursuer_policy=algorithm, seeds=(3,))
    ours = MemberTraining(run, lambda columns: None)
    theirs = MemberTraining(run, lambda columns: None)
    try:
        while not ours.finished():
            ours.iteration()
        theirs.experiment.run()  # closes the experiment at its end
        a = cb.actor_state(ours.experiment, "pursuer")
        b = cb.actor_state(theirs.experiment, "pursuer")
    finally:
        ours.close()
        theirs._folder.cleanup()
    assert all(torch.equal(x, y) for x, y in zip(a["weights"], b["weights"], strict=True))


def test_a_training_restored_from_its_state_goes_on_exactly(tiny, tmp_path):
    run = presets.build_run(presets.load_preset(str(tiny)))
    cells, members = [run], [(0, 0), (0, 1)]
    whole = MarlTraining(cells, members)
    while whole.advance():
        pass
    part = MarlTraining(cells, members)
    for _ in range(2):
        part.advance()
    checkpoints.save(tmp_path / "state.pt", part.state_dict())
    part.close()
    resumed = MarlTraining(cells, members)
    resumed.load_state_dict(checkpoints.load(tmp_path / "state.pt"))
    while resumed.advance():
        pass

    def same(a, b) -> bool:
        return json.dumps(a, default=str) == json.dumps(b, default=str)  # NaN == NaN

    assert same(resumed.records, whole.records) and resumed.frames == whole.frames
    for side, networks in whole.policy_state().items():
        for x, y in zip(networks["actors"], resumed.policy_state()[side]["actors"]):
            assert all(torch.equal(u, v) for u, v in zip(x["weights"], y["weights"]))


# -- killed, interrupted, refused ------------------------------------------------------------


def killed_mid_training(out: Path, args: list, log: Path, sig: int) -> subprocess.Popen:
    """Start the training, send `sig` to its process group once its first checkpoint is
    written, and wait for it to end."""
    proc = start(args, log)
    deadline = time.monotonic() + DEADLINE_S
    try:
        wait_until((out / "checkpoint.pt").is_file, proc, log, "the first checkpoint", deadline)
    finally:
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass
        proc.wait(timeout=DEADLINE_S)
    return proc


@pytest.fixture(scope="module")
def slow(tmp_path_factory) -> tuple[list, Path]:
    """The command of a training of 12 iterations per run, and its uninterrupted folder."""
    tmp = tmp_path_factory.mktemp("slow")
    args = ["train", "--preset", preset(tmp, frames=1440), "--quiet", "--log-episodes", "test:all"]
    run_to_end([*args, "--out", tmp / "whole"], tmp / "whole.log")
    return args, tmp / "whole"


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT], ids=["SIGKILL", "SIGINT"])
def test_a_stopped_run_resumes_to_an_uninterrupted_runs_files(slow, tmp_path, sig):
    args, whole = slow
    out = tmp_path / "stopped"
    proc = killed_mid_training(out, [*args, "--out", out], tmp_path / "stopped.log", sig)
    state = checkpoints.load(out / "checkpoint.pt")
    assert len(state["marl"]["actors"]) < 2, "stopped after its training: nothing to resume"
    if sig == signal.SIGINT:
        assert proc.returncode == 130
        said = (tmp_path / "stopped.log").read_text()
        assert f"checkpoint written to {out / 'checkpoint.pt'}; resume with:" in said
    said = run_to_end([*args, "--out", out], tmp_path / "resumed.log")
    assert "resuming from" in said
    assert (out / "episodes.csv").read_text() == (whole / "episodes.csv").read_text()
    a = json.loads((out / "summary.json").read_text())
    assert a == json.loads((whole / "summary.json").read_text())
    mine = torch.load(out / "policy.pt", weights_only=True)["networks"]["pursuer"]["actors"]
    theirs = torch.load(whole / "policy.pt", weights_only=True)["networks"]["pursuer"]["actors"]
    for x, y in zip(mine, theirs, strict=True):
        assert all(torch.equal(u, v) for u, v in zip(x["weights"], y["weights"]))
    logs = sorted(p.relative_to(out) for p in (out / "logs").rglob("*.mcap"))
    assert logs == sorted(p.relative_to(whole) for p in (whole / "logs").rglob("*.mcap"))


def test_what_a_benchmarl_run_refuses(tiny, tmp_path):
    base = ["train", "--preset", tiny, "--out", tmp_path / "run"]
    refused = {
        ("--log-episodes", "train:0"): "are played in BenchMARL's envs and are not logged",
        ("--set", "marl.experiment.max_n_frames=10"): "marl.frames or marl.episode_frames",
        ("--set", "marl.experiment.lr_typo=1"): "has no field 'lr_typo'",
        ("--set", "marl.algorithm.clip=1"): "marl.algorithm (mappo) has no field 'clip'",
        ("--set", "marl.model.activation_class=swish"): "activation_class='swish' is invalid",
        ("--evader-policy", "crs-dqn"): "cannot learn in one run",
        ("--evader-policy", "qmix"): "on-policy",
    }
    for option, words in refused.items():
        assert words in error_of([*base, *option]), option
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="torch sees no CUDA device")
def test_a_benchmarl_run_on_cuda(tiny, tmp_path):
    out = train(tmp_path / "run", "--preset", tiny, "--device", "cuda", "--seeds", "1")
    assert json.loads((out / "summary.json").read_text())["episodes"] == 3


def test_tensorboard_logs_the_training_and_its_losses(tiny, tmp_path):
    pytest.importorskip("tensorboard", reason="the tensorboard extra is not installed here")
    out = train(tmp_path / "run", "--preset", tiny, "--seeds", "1", "--tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(out / "tensorboard" / "run000")).Reload()
    assert "train/success" in events.Tags()["scalars"]
    losses = EventAccumulator(str(out / "tensorboard" / "run000" / "losses")).Reload()
    assert "losses/loss_objective_pursuer" in losses.Tags()["scalars"]


# -- a sweep with a policy axis --------------------------------------------------------------

GRID = """\
[grid]
experiment = "learners"
pursuer_policy = ["crs-dqn", "mappo"]
"""


def grid_file(tmp: Path) -> Path:
    """GRID over the tiny preset's base (240 env steps per run; the setting decides the
    boundary and the masks, --seeds the seeds)."""
    text = PRESET.format(frames=240)
    for line in (
        'pursuer_policy = "mappo"',
        "seeds = [0, 1]",
        'boundary = "wall"',
        'pursuer_mask = "halfplane"',
        'evader_mask = "halfplane"',
    ):
        text = text.replace(line + "\n", "")
    path = tmp / "learners.toml"
    path.write_text(GRID + text)
    return path


def sweep(grid: Path, out: Path, *options) -> dict:
    args = ["sweep", grid, "--setting", "walled-halfplane", "--out", out, "--quiet", *options]
    assert main([str(a) for a in args]) == out
    return {p.name: json.loads(p.read_text()) for p in sorted((out / "rows").glob("*.json"))}


@pytest.fixture(scope="module")
def swept(tmp_path_factory) -> tuple[Path, dict]:
    tmp = tmp_path_factory.mktemp("sweep")
    grid = grid_file(tmp)
    return grid, sweep(grid, tmp / "local")


def test_a_sweep_with_a_policy_axis(swept):
    grid, rows = swept
    made = {row["run"]["pursuer_policy"]: row for row in rows.values()}
    assert set(made) == {"crs-dqn", "mappo"}
    marl = made["mappo"]
    assert marl["env_steps"]["train"] == 240 and marl["test"]["episodes"] == 3
    assert marl["axes"]["learners"]["pursuer_policy"] == "mappo"
    assert set(marl["crossplay"]) == {"learned-vs-rule", "learned-vs-random"}
    own = marl["crossplay"]["learned-vs-rule"]["success_rate"]
    assert np.isclose(own, marl["test"]["success_rate"])
    # a rerun into the folder finds every row and trains nothing
    again = sweep(grid, grid.parent / "local")
    assert again == rows


def test_the_ray_backend_gives_the_local_rows(swept, tmp_path):
    pytest.importorskip("ray", reason="the ray extra is not installed here")
    from crs_mujoco.experiments.rows import result_part

    grid, rows = swept
    remote = sweep(grid, tmp_path / "ray", "--backend", "ray")
    import ray

    ray.shutdown()
    assert sorted(remote) == sorted(rows)
    for name in rows:
        assert result_part(remote[name]) == result_part(rows[name]), name


def test_a_replay_buffer_cut_to_the_budget_trains_as_benchmarls_whole_one(tiny, monkeypatch):
    """The harness allocates an off-policy buffer of the budget's frames, not BenchMARL's
    1,000,000 (a checkpoint holds it whole): it never fills, and the weights are those of
    a training with BenchMARL's buffer."""
    import crs_mujoco.experiments.marl as marl

    run = presets.build_run(presets.load_preset(str(tiny)))
    run = dataclasses.replace(run, pursuer_policy="iql", seeds=(0,))
    cut = MemberTraining(run, lambda columns: None)
    keep = marl.experiment_config

    def whole(*args):
        config = keep(*args)
        config.off_policy_memory_size = 1_000_000  # BenchMARL's default
        return config

    monkeypatch.setattr(marl, "experiment_config", whole)
    big = MemberTraining(run, lambda columns: None)
    try:
        assert cut.experiment.config.off_policy_memory_size == 480
        assert big.experiment.config.off_policy_memory_size == 1_000_000
        for member in (cut, big):
            while not member.finished():
                member.iteration()
        assert len(cut.experiment.replay_buffers["pursuer"]) == 480
        a, b = (cb.actor_state(m.experiment, "pursuer") for m in (cut, big))
    finally:
        cut.close()
        big.close()
    assert all(torch.equal(x, y) for x, y in zip(a["weights"], b["weights"], strict=True))
