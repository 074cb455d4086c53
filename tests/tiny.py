"""Command-line options of a training that takes a few seconds, for end-to-end tests."""

TINY = [
    "--preset",
    "smoke",
    "--set",
    "env.arena_size=[20,20]",
    "--set",
    "env.max_steps=20",
    "--set",
    "dqn.learning_starts=10",
    "--set",
    "dqn.hidden=[16]",
    "--set",
    "dqn.batch_size=8",
    "--set",
    "run.device=cpu",
    "--set",
    "run.torch_threads=1",
    "--quiet",
]
"""`crs-mujoco train` options of a small walled game and a small learner (add --episodes,
--test-episodes and --out)."""

TINY_LEARNER = """\
[dqn]
hidden = [16]
batch_size = 8
buffer_size = 200
learning_starts = 20
target_sync = 10
eps_decay_episodes = 4

[run]
pursuer_policy = "crs-dqn"
evader_policy = "{evader}"
train_episodes = 4
test_episodes = 3
seeds = [0, 1]
device = "cpu"
torch_threads = 1
checkpoint_every = 1
"""
"""The [dqn] and [run] tables of a preset file that trains in a few seconds (2 seeds of
4 + 3 episodes, checkpoints every episode); `tiny_preset` puts an [env] table on top."""


def tiny_preset(env: str, evader: str = "rule") -> str:
    """A preset file's text: the [env] table of the lines `env`, then TINY_LEARNER with
    the evaders' policy `evader`."""
    return f"[env]\n{env.strip()}\n\n" + TINY_LEARNER.format(evader=evader)
