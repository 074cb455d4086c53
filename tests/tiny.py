"""Command-line options, commands and a sweep grid of trainings that take a few seconds,
for end-to-end tests."""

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


TINY_TRAIN = ["train", *TINY, "--episodes", "2", "--test-episodes", "2"]
"""A `crs-mujoco train` command of 2 + 2 episodes on TINY (add --out and any options)."""

TINY_ROLLOUT = [
    "rollout",
    "--episodes",
    "2",
    "--set",
    "arena_size=[20,20]",
    "--set",
    "max_steps=5",
    "--quiet",
]
"""A `crs-mujoco rollout` command of 2 episodes of at most 5 steps in a 20 x 20 walled
arena (add --out and any options)."""


def tiny_grid(episodes: int = 2) -> str:
    """A sweep grid file's text: two cells (delay tau 1 and 3) in one chunk, a 20 x 20
    arena, episodes of at most 8 steps, `episodes` training episodes and 2 test episodes
    per cell (about a second at 2)."""
    return f"""\
[grid]
experiment = "delay"
tau = [1, 3]

[env]
arena_size = [20, 20]
max_steps = 8
n_pursuers = 1

[dqn]
learning_starts = 8
eps_decay_episodes = 2
batch_size = 8
hidden = [16]

[run]
train_episodes = {episodes}
test_episodes = 2
torch_threads = 1
device = "cpu"
"""
