"""Per-step random streams (`game/streams.py`) and the sensor's seam for drawing from them."""

from __future__ import annotations

import numpy as np
import pytest

from crs_mujoco import BatchedPursuit, EnvConfig
from crs_mujoco.game import sensor, streams
from crs_mujoco.game.sensor import MISSING, perceive
from crs_mujoco.record.mcap.reader import read_log
from crs_mujoco.record.mcap.verify import verify_log
from crs_mujoco.record.mcap.writer import write_log
from crs_mujoco.record.trace import EpisodeRecorder

# Known-answer vectors of Philox-4x32-10 (Random123's kat_vectors): counter, key, result.
KAT = [
    ((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    (
        (0xFFFFFFFF,) * 4,
        (0xFFFFFFFF,) * 2,
        (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD),
    ),
    (
        (0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344),
        (0xA4093822, 0x299F31D0),
        (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1),
    ),
]


@pytest.mark.parametrize(("counter", "key", "want"), KAT)
def test_philox_matches_the_known_answers(counter, key, want):
    got = streams.philox4x32(np.array(counter, np.uint32), np.array(key, np.uint32))
    assert [int(w) for w in got] == list(want)


def test_philox_is_batched_word_for_word():
    counters = np.array([c for c, _, _ in KAT], np.uint32)
    keys = np.array([k for _, k, _ in KAT], np.uint32)
    got = streams.philox4x32(counters, keys)
    assert got.tolist() == [list(w) for _, _, w in KAT]


def test_uniforms_are_uniform_and_depend_on_key_step_and_purpose():
    B = 20_000
    keys = np.stack([np.arange(B), np.full(B, 7)], -1).astype(np.uint32)
    u = streams.uniforms(keys, np.arange(B) % 150, streams.SENSOR, 6)
    assert u.shape == (B, 6) and u.min() >= 0.0 and u.max() < 1.0
    # mean 1/2 and variance 1/12, within 5 standard errors
    assert np.abs(u.mean(0) - 0.5).max() < 5 * np.sqrt(1 / 12 / B)
    assert np.abs(u.var(0) - 1 / 12).max() < 5 * np.sqrt(1 / 180 / B)
    # neighbouring columns are uncorrelated
    corr = np.corrcoef(u.T)[np.triu_indices(6, 1)]
    assert np.abs(corr).max() < 5 / np.sqrt(B)
    one = streams.uniforms(keys[:1], np.array([3]), streams.SENSOR, 4)
    assert not np.array_equal(one, streams.uniforms(keys[:1], np.array([4]), streams.SENSOR, 4))
    assert not np.array_equal(one, streams.uniforms(keys[1:2], np.array([3]), streams.SENSOR, 4))
    assert not np.array_equal(one, streams.uniforms(keys[:1], np.array([3]), 2, 4))
    # asking for more draws extends the stream without changing its beginning
    assert np.array_equal(streams.uniforms(keys[:1], np.array([3]), 1, 9)[:, :4], one)


def test_episode_keys_depend_on_the_whole_seed_and_nothing_else():
    big = 2**127 + 12345  # an entropy of 128 bits, as SeedSequence() draws
    entropy = [11, 11, 11, 12, big, big + 2**70, 2**200 + 5]
    seed_key = [2, 2, 3, 2, 2, 2, 2]
    episode = [5, 6, 5, 5, 5, 5, 5]
    keys = streams.episode_keys(entropy, seed_key, episode)
    assert keys.dtype == np.uint32 and keys.shape == (7, 2)
    assert len({tuple(k) for k in keys.tolist()}) == 7  # every part of the seed matters
    again = streams.episode_keys(entropy[::-1], seed_key[::-1], episode[::-1])[::-1]
    assert np.array_equal(keys, again)  # env by env, whatever the batch


class LossySensor:
    """A sensor for the test only: the paper's bands, then every link lost with p = 1/2."""

    draws = 1

    def perceive(
        self, params, pursuer_pos, evader_pos, evader_in_play, history, t, visible, noise, reports
    ):
        lost = noise[..., 0] < 0.5
        return perceive(
            pursuer_pos,
            evader_pos,
            evader_in_play,
            history,
            t,
            params.rc,
            params.rd,
            params.tau,
            ~lost if visible is None else visible & ~lost,
        )


CFG = EnvConfig(arena_size=(30, 30), rc=8.0, rd=16.0, tau=2, boundary="wall", max_steps=25)


@pytest.fixture
def lossy(monkeypatch):
    monkeypatch.setattr(sensor, "model_for", lambda params: LossySensor())


def _play(env: BatchedPursuit, seed, steps: int, recorder=None):
    obs, _ = env.reset(seed=seed)
    if recorder is not None:
        recorder.start(env)
    regimes = [obs.perception.regime.copy()]
    seeds = [seed] * env.num_envs if np.ndim(seed) == 0 else seed
    rngs = [np.random.default_rng(s) for s in seeds]  # each env's own hover draws
    for _ in range(steps):
        p, e = env.rule_actions()
        hover = np.stack([rng.random(p.shape[1]) < 0.2 for rng in rngs])
        p = np.where(hover, 8, p)
        result = env.step(p, e)
        if recorder is not None:
            recorder.record(env, obs, p, e, result)
        obs = result.obs
        regimes.append(result.info["regime"].copy())
    return np.stack(regimes)


def test_a_drawing_sensor_draws_from_each_episodes_stream(lossy):
    regimes = _play(BatchedPursuit(CFG, 4), [3, 4, 5, 6], 60)
    # the draws do something: links within rc are lost about half the time
    assert (regimes == MISSING).mean() > 0.3
    # a batch equals its envs alone, step for step (each env's draws are its own)
    for b, seed in enumerate([3, 4, 5, 6]):
        alone = _play(BatchedPursuit(CFG, 1), [seed], 60)
        assert np.array_equal(alone[:, 0], regimes[:, b])
    # and the same seeds give the same draws again
    assert np.array_equal(_play(BatchedPursuit(CFG, 4), [3, 4, 5, 6], 60), regimes)


def test_episodes_with_a_drawing_sensor_replay_exactly_from_their_log(lossy, tmp_path):
    env = BatchedPursuit(CFG, 2)
    recorder = EpisodeRecorder(lambda b, episode: episode < 2)
    _play(env, 9, 80, recorder)
    traces = recorder.pop_finished()
    assert len(traces) >= 2
    path = write_log(tmp_path / "lossy.mcap", traces)
    assert verify_log(read_log(path)) == []
    # the log records the lost links: re-simulating with the paper's sensor diverges
    sensor_model = sensor.model_for
    try:
        sensor.model_for = lambda params: sensor.PAPER_SENSOR
        assert verify_log(read_log(path)) != []
    finally:
        sensor.model_for = sensor_model
