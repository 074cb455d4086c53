"""The communication channel (game/sensor.py: ChannelSensor; docs/rules.md: Communication
channel): drawn delays, packet loss, stale reports and ages, at their thresholds, in
distribution, and end to end (batched equals alone, replay from the seed)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from crs_mujoco import BatchedPursuit, EnvConfig
from crs_mujoco.game import core, streams
from crs_mujoco.game.params import as_params, batch_params
from crs_mujoco.game.sensor import (
    CHANNEL_SENSOR,
    DELAYED,
    FRESH,
    MISSING,
    PAPER_SENSOR,
    STALE,
    Reports,
    draw_delay,
    model_for,
    no_reports,
)

# One pursuer at the origin's side, one evader; rc 4, rd 10, tau 3.
BASE = EnvConfig(arena_size=(40, 40), rc=4.0, rd=10.0, tau=3, max_steps=60)
PURSUER = np.array([[[10, 10]]])  # (B=1, NP=1, 2)


def look(config, evader, t, noise, reports=None, history=None):
    """ChannelSensor's perception of one evader at `evader` (x, y) at time t, with the
    uniforms `noise` = (delay's, loss's), and the evader's true position at time s being
    (100 + s, 200 + s) in the history (so a perceived position names its time)."""
    params = as_params(config)
    H = params.history_len
    if history is None:
        history = np.zeros((1, H, 1, 2), dtype=np.int64)
        for s in range(max(0, t - H + 1), t + 1):
            history[0, s % H, 0] = (100 + s, 200 + s)
    evader_pos = np.array([[evader]])
    history[0, t % H, 0] = evader
    return CHANNEL_SENSOR.perceive(
        params,
        PURSUER,
        evader_pos,
        np.ones((1, 1), bool),
        history,
        np.array([t]),
        None,
        np.array(noise, dtype=np.float64).reshape(1, 1, 1, 2),
        reports,
    )


def one(perception):
    """(regime, perceived (x, y), age) of the single link."""
    return (
        int(perception.regime[0, 0, 0]),
        tuple(int(v) for v in perception.position[0, 0, 0]),
        int(perception.age[0, 0, 0]),
    )


# -- the defaults are the paper's ---------------------------------------------------------
def test_the_channel_with_default_knobs_perceives_exactly_as_the_paper():
    """Random teams, radii, tau, times and visibility: ChannelSensor with the default
    knobs (whatever uniforms it is handed) gives the paper sensor's regimes, positions,
    distances and ages; and a default batch uses the paper's sensor, which draws nothing."""
    rng = np.random.default_rng(1)
    for trial in range(40):
        tau = int(rng.integers(0, 6))
        config = EnvConfig(
            arena_size=(30, 30),
            rc=float(rng.integers(1, 8)),
            rd=15.0,
            tau=tau,
            known_start=trial % 4 < 2,  # with and without the start known
        )
        params = as_params(config)
        B, NP, NE, H = 16, 3, 2, params.history_len
        p = rng.integers(1, 29, (B, NP, 2))
        e = rng.integers(1, 29, (B, NE, 2))
        history = rng.integers(1, 29, (B, H, NE, 2))
        t = rng.integers(0, 10, B)
        in_play = rng.random((B, NE)) < 0.8
        visible = rng.random((B, NP, NE)) < 0.9 if trial % 2 else None
        noise = rng.random((B, NP, NE, 2))
        args = (params, p, e, in_play, history, t, visible)
        paper = PAPER_SENSOR.perceive(*args, None, None)
        channel = CHANNEL_SENSOR.perceive(*args, noise, None)
        for name in ("regime", "position", "distance", "age"):
            np.testing.assert_array_equal(getattr(channel, name), getattr(paper, name), name)
    assert model_for(as_params(EnvConfig())) is PAPER_SENSOR
    assert model_for(as_params(EnvConfig(packet_loss=0.1))) is CHANNEL_SENSOR


# -- thresholds ---------------------------------------------------------------------------
def test_a_known_start_reports_the_start_until_a_drawn_delay_has_passed():
    """A uniform delay of 1..3 drawn as 3 (u near 1): at t = 2 the report would predate
    the start, so it is missing, or the start (time 0, age 2) with known_start; at t = 3
    both report time 0 (age 3)."""
    jitter = dataclasses.replace(BASE, tau_dist="uniform", tau_min=1)
    known = dataclasses.replace(jitter, known_start=True)
    delayed_cell = (16, 10)
    assert one(look(jitter, delayed_cell, 2, (0.99, 0.5)))[0] == MISSING
    assert one(look(known, delayed_cell, 2, (0.99, 0.5))) == (DELAYED, (100, 200), 2)
    assert one(look(known, delayed_cell, 3, (0.99, 0.5))) == (DELAYED, (100, 200), 3)
    assert one(look(jitter, delayed_cell, 3, (0.99, 0.5))) == (DELAYED, (100, 200), 3)
    # a drawn delay of 1 (u = 0) has passed at t = 2 either way: the report of time 1
    assert one(look(known, delayed_cell, 2, (0.0, 0.5))) == (DELAYED, (101, 201), 1)
    # a lost report stays lost, start known or not
    lossy = dataclasses.replace(known, packet_loss=0.5)
    assert one(look(lossy, delayed_cell, 2, (0.99, 0.1)))[0] == MISSING


def test_packet_loss_zero_never_loses_and_a_report_is_lost_below_the_probability():
    delayed_cell = (16, 10)  # 6 cells away: the delayed band
    at_zero = dataclasses.replace(BASE, packet_loss=0.0)
    assert one(look(at_zero, delayed_cell, 7, (0.5, 0.0)))[0] == DELAYED  # u = 0 is not < 0
    near_one = dataclasses.replace(BASE, packet_loss=0.999999)
    assert one(look(near_one, delayed_cell, 7, (0.5, 0.999998)))[0] == MISSING  # lost
    assert one(look(near_one, delayed_cell, 7, (0.5, 0.999999)))[0] == DELAYED  # u = p: kept
    # the fresh band loses nothing unless loss_in_fresh
    fresh_cell = (13, 10)
    assert one(look(near_one, fresh_cell, 7, (0.5, 0.0))) == (FRESH, fresh_cell, 0)
    everywhere = dataclasses.replace(near_one, loss_in_fresh=True)
    assert one(look(everywhere, fresh_cell, 7, (0.5, 0.0)))[0] == MISSING


def test_a_delayed_report_shows_the_position_of_t_minus_d_and_needs_t_minus_d_at_least_0():
    uniform = dataclasses.replace(BASE, tau_dist="uniform", tau_min=1, tau=3)
    cell = (16, 10)
    # u = 0 draws tau_min = 1; u just below 1 draws tau = 3; u = 1/3 and 2/3 are the edges
    assert one(look(uniform, cell, 7, (0.0, 0.9))) == (DELAYED, (106, 206), 1)
    assert one(look(uniform, cell, 7, (np.nextafter(1 / 3, 0), 0.9)))[2] == 1
    assert one(look(uniform, cell, 7, (1 / 3, 0.9)))[2] == 2
    assert one(look(uniform, cell, 7, (2 / 3, 0.9)))[2] == 3
    assert one(look(uniform, cell, 7, (np.nextafter(1.0, 0), 0.9))) == (DELAYED, (104, 204), 3)
    # at t = 2 a delay of 3 has no report (t - d < 0); a delay of 2 has (t - d = 0)
    assert one(look(uniform, cell, 2, (0.9, 0.9)))[0] == MISSING
    assert one(look(uniform, cell, 2, (0.5, 0.9))) == (DELAYED, (100, 200), 2)


def test_geometric_delays_invert_at_their_edges_and_stop_at_the_cap():
    geometric = dataclasses.replace(BASE, tau_dist="geometric", tau_min=1, tau=3, tau_max=5)
    params = as_params(geometric)
    q = 1 / 3  # mean tau - tau_min = 2 = (1 - q) / q
    # P(G >= g) = (1 - q)^g: u below 1 - (1 - q)^g draws G < g, above it G >= g (the
    # edge itself is a rounding away from either side)
    edges = [1 - (1 - q) ** g for g in range(1, 6)]
    u = np.array([0.0, *[x - 1e-12 for x in edges], *[x + 1e-12 for x in edges], 0.999999])
    d = draw_delay(params, u.reshape(1, 1, -1))[0, 0]
    assert d.tolist() == [1, 1, 2, 3, 4, 5, 2, 3, 4, 5, 5, 5]  # 1 + G, capped at 5
    no_spread = dataclasses.replace(geometric, tau_min=3)  # tau == tau_min: always tau
    assert set(draw_delay(as_params(no_spread), u.reshape(1, 1, -1)).ravel()) == {3}
    assert EnvConfig(tau=4, tau_dist="geometric").max_delay == 12  # 3 tau by default
    assert EnvConfig(tau=4, tau_dist="geometric").history_len == 13


def test_a_stale_report_lasts_exactly_max_report_age_steps_after_it_arrived():
    keep = dataclasses.replace(BASE, max_report_age=2)
    cell, far = (16, 10), (30, 30)  # delayed band; beyond rd
    reports = no_reports(PURSUER, 1)
    seen = look(keep, cell, 7, (0.5, 0.9), reports)  # a report arrives at 7, age tau = 3
    assert one(seen) == (DELAYED, (104, 204), 3)
    reports = seen.reports
    assert reports.arrival.tolist() == [[[7]]] and reports.time.tolist() == [[[4]]]
    # without reports the link is stale for 2 steps, its age growing, then missing
    for t, expected in ((8, (STALE, (104, 204), 4)), (9, (STALE, (104, 204), 5))):
        seen = look(keep, far, t, (0.5, 0.9), reports)
        assert one(seen) == expected
        reports = seen.reports
    after = look(keep, far, 10, (0.5, 0.9), reports)
    assert one(after)[0] == MISSING and one(after)[2] == -1
    # a lost report leaves the link stale too, and its distance is to the kept position
    lost = dataclasses.replace(keep, packet_loss=0.5)
    seen = look(
        lost, cell, 8, (0.5, 0.1), look(keep, cell, 7, (0.5, 0.9), no_reports(PURSUER, 1)).reports
    )
    assert one(seen) == (STALE, (104, 204), 4)
    assert seen.distance[0, 0, 0] == pytest.approx(np.hypot(94, 194))
    # with max_report_age 0 (the default) nothing is stale
    default = look(BASE, far, 8, (0.5, 0.9), reports)
    assert one(default)[0] == MISSING


def test_the_newest_arrival_replaces_the_kept_report_even_if_it_shows_an_older_position():
    jitter = dataclasses.replace(BASE, tau_dist="uniform", tau_min=1, tau=3, max_report_age=5)
    cell, far = (16, 10), (30, 30)
    first = look(jitter, cell, 7, (0.0, 0.9), no_reports(PURSUER, 1))  # d = 1: time 6
    second = look(jitter, cell, 8, (0.99, 0.9), first.reports)  # d = 3: time 5, older
    assert one(second) == (DELAYED, (105, 205), 3)
    stale = look(jitter, far, 9, (0.5, 0.9), second.reports)
    assert one(stale) == (STALE, (105, 205), 4)  # the newest arrival, not the newest position


def test_an_evader_out_of_play_is_missing_and_its_report_dropped():
    keep = dataclasses.replace(BASE, max_report_age=3)
    params = as_params(keep)
    reports = Reports(
        np.array([[[[12, 12]]]]), np.array([[[5]]]), np.array([[[6]]])
    )  # arrived at 6
    H = params.history_len
    out = CHANNEL_SENSOR.perceive(
        params,
        PURSUER,
        np.array([[[30, 30]]]),
        np.zeros((1, 1), bool),
        np.zeros((1, H, 1, 2), np.int64),
        np.array([7]),
        None,
        np.full((1, 1, 1, 2), 0.5),
        reports,
    )
    assert int(out.regime[0, 0, 0]) == MISSING and out.reports.arrival.tolist() == [[[-1]]]


# -- distributions ------------------------------------------------------------------------
def _delays(config: EnvConfig, n: int = 200_000) -> np.ndarray:
    """n delays drawn from the episode streams' sensor uniforms (the draws the game uses)."""
    keys = streams.episode_keys(np.arange(8), np.zeros(8, np.int64), np.zeros(8, np.int64))
    t = np.arange(n // 8 // 2)
    u = np.stack([streams.uniforms(keys, np.full(8, s), streams.SENSOR, 2) for s in t])
    return draw_delay(as_params(config), u[..., 0].reshape(1, 1, -1)).ravel()


def test_uniform_delays_are_uniform_on_tau_min_to_tau():
    d = _delays(EnvConfig(tau=6, tau_dist="uniform", tau_min=2))
    counts = np.bincount(d, minlength=8)[2:7]
    assert d.min() == 2 and d.max() == 6
    expected = len(d) / 5
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    assert chi2 < 18.5  # 4 degrees of freedom: p = 0.001


def test_geometric_delays_have_mean_tau_and_geometric_tails_and_pile_up_at_the_cap():
    tau, low = 5, 1
    q = 1 / (tau - low + 1)
    wide = _delays(EnvConfig(tau=tau, tau_dist="geometric", tau_min=low, tau_max=200))
    assert wide.mean() == pytest.approx(tau, abs=0.05)  # se of the mean about 0.01
    counts = np.bincount(wide - low, minlength=12)[:12].astype(float)
    pmf = q * (1 - q) ** np.arange(12)
    chi2 = float(((counts - len(wide) * pmf) ** 2 / (len(wide) * pmf)).sum())
    assert chi2 < 32.9  # 11 degrees of freedom (the tail beyond 11 left out): p = 0.001
    capped = _delays(EnvConfig(tau=tau, tau_dist="geometric", tau_min=low, tau_max=8))
    assert capped.max() == 8
    at_cap = float((capped == 8).mean())
    assert at_cap == pytest.approx((1 - q) ** (8 - low), abs=0.005)  # P(G >= 7)


# -- end to end -----------------------------------------------------------------------------
CHANNEL = EnvConfig(
    arena_size=(30, 30),
    n_pursuers=2,
    n_evaders=2,
    rc=3.0,
    rd=12.0,
    tau=3,
    tau_dist="uniform",
    tau_min=1,
    packet_loss=0.3,
    max_report_age=2,
    max_steps=30,
    boundary="wall",
    scenario=2,
)


def _moves(num_envs: int, steps: int, seed: int = 5) -> list:
    rng = np.random.default_rng(seed)
    return [
        (rng.integers(0, 9, (num_envs, 2)), rng.integers(0, 13, (num_envs, 2)))
        for _ in range(steps)
    ]


def _run(env, moves):
    """Per step: the regimes, perceived positions, ages, pursuer rewards and observations."""
    out = []
    for pa, ea in moves:
        r = env.step(pa, ea)
        info = r.info
        out.append(
            (info["regime"], info["perceived_pos"], info["age"], r.pursuer_reward, r.obs.pursuer)
        )
    return [tuple(np.array(x) for x in step) for step in out]


def test_a_batch_equals_its_envs_alone_and_replays_from_its_seed():
    seeds = [4, 8, 15]
    moves = _moves(3, 120)
    batch = BatchedPursuit(CHANNEL, 3)
    batch.reset(seed=seeds)
    together = _run(batch, moves)
    for b, seed in enumerate(seeds):
        alone = BatchedPursuit(CHANNEL, 1)
        alone.reset(seed=seed)
        mine = _run(alone, [(pa[b : b + 1], ea[b : b + 1]) for pa, ea in moves])
        for step, (x, y) in enumerate(zip(mine, together)):
            for a, c in zip(x, y):
                np.testing.assert_array_equal(a[0], c[b], err_msg=f"env {b}, step {step}")
    again = BatchedPursuit(CHANNEL, 3)
    again.reset(seed=seeds)
    for first, second in zip(together, _run(again, moves)):
        for a, c in zip(first, second):
            np.testing.assert_array_equal(a, c)
    regimes = np.concatenate([r[0].ravel() for r in together])
    assert {FRESH, DELAYED, MISSING, STALE} <= set(regimes.tolist())  # every regime met


def test_default_envs_of_a_mixed_batch_play_as_in_a_default_batch():
    plain = dataclasses.replace(CHANNEL, tau_dist="fixed", packet_loss=0.0, max_report_age=0)
    mixed = BatchedPursuit([plain, CHANNEL, plain], 3)
    pure = BatchedPursuit(plain, 3)
    mixed.reset(seed=[1, 2, 3])
    pure.reset(seed=[1, 2, 3])
    moves = _moves(3, 100)
    for a, b in zip(_run(mixed, moves), _run(pure, moves)):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x[[0, 2]], y[[0, 2]])
    assert batch_params([plain, CHANNEL, plain], 3).history_len == 4


def test_episodes_with_the_channel_replay_exactly_from_their_mcap_log(tmp_path):
    from crs_mujoco.record.mcap.reader import read_log
    from crs_mujoco.record.mcap.verify import verify_log
    from crs_mujoco.record.mcap.writer import write_log
    from crs_mujoco.record.trace import EpisodeRecorder

    env = BatchedPursuit(CHANNEL, 2)
    env.reset(seed=3)
    recorder = EpisodeRecorder(lambda b, ep: ep < 2, lambda b, ep: {"env": b})
    recorder.start(env)
    rng = np.random.default_rng(0)
    while len(recorder.finished) < 3:
        obs = env.obs
        pa, ea = rng.integers(0, 9, (2, 2)), rng.integers(0, 13, (2, 2))
        result = env.step(pa, ea)
        recorder.record(env, obs, pa, ea, result)
    traces = recorder.pop_finished()
    stale = sum(int((f.regime == STALE).sum()) for tr in traces for f in tr.frames)
    assert stale > 0
    path = tmp_path / "channel.mcap"
    write_log(path, traces, {"phase": "test"}, {"versions": {}, "git_revision": "x"})
    contents = read_log(path)
    assert all(f.age is not None for tr in contents.traces for f in tr.frames)
    assert verify_log(contents) == []
    # a log whose ages were changed is caught
    tr = contents.traces[0]
    frames = list(tr.frames)
    f = frames[3]
    frames[3] = dataclasses.replace(f, age=f.age + 1)
    tampered = dataclasses.replace(contents, traces=[dataclasses.replace(tr, frames=frames)])
    assert any(d.what == "sensor ages" for d in verify_log(tampered))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"tau_dist": "poisson"}, "tau_dist"),
        ({"known_start": "yes"}, "known_start"),
        ({"tau_dist": "uniform", "tau_min": 6}, "tau_min"),
        ({"tau_min": -1}, "tau_min"),
        ({"tau_max": 4}, "tau_max"),
        ({"tau_max": 2.5}, "tau_max"),
        ({"packet_loss": 1.0}, "packet_loss"),
        ({"packet_loss": -0.1}, "packet_loss"),
        ({"packet_loss": "0.1"}, "packet_loss"),
        ({"loss_in_fresh": 1}, "loss_in_fresh"),
        ({"max_report_age": -2}, "max_report_age"),
        ({"max_report_age": 1.5}, "max_report_age"),
    ],
)
def test_bad_channel_knobs_name_the_field(kwargs, match):
    with pytest.raises(ValueError, match=f"EnvConfig.{match}="):
        EnvConfig(**kwargs)


def test_channel_knobs_are_accepted_at_their_edges():
    """tau_max = tau (a geometric delay that is always tau_min + 0.. capped at tau),
    tau_min = tau (a uniform delay of exactly tau), a loss just under 1."""
    assert EnvConfig(tau=5, tau_dist="geometric", tau_min=1, tau_max=5).max_delay == 5
    assert EnvConfig(tau=5, tau_dist="uniform", tau_min=5).max_delay == 5
    assert EnvConfig(packet_loss=0.999).packet_loss == 0.999


def test_initial_reports_are_those_of_t_0():
    """A report that arrives at t = 0 is kept: at t = 1 without a report the link is stale."""
    keep = dataclasses.replace(BASE, max_report_age=1, rc=8.0, rd=9.0)
    state = core.initial_state(keep, np.array([[[10, 10]]]), np.array([[[14, 10]]]))
    assert state.report_arrival.tolist() == [[[0]]]
    assert state.report_position.tolist() == [[[[14, 10]]]]


def test_episode_records_count_the_link_steps_of_each_regime():
    """`episodes.csv`'s sensor columns: the shares of the pursuer-evader link-steps the
    pursuers saw in each regime (they sum to 1) and the mean age of the perceived ones;
    stale links appear only where reports are kept, and their ages exceed the delay."""
    from crs_mujoco.experiments.rollout import play
    from crs_mujoco.game.metrics import LINK_COLUMNS
    from crs_mujoco.game.policies import uniform as uniform_moves

    def moves(side):
        return lambda obs, rng: uniform_moves(getattr(obs, f"{side}_mask").astype(bool), rng)

    kept, _ = play(CHANNEL, moves("pursuer"), moves("evader"), 12, num_envs=4, progress=False)
    plain = dataclasses.replace(CHANNEL, max_report_age=0)
    lost, _ = play(plain, moves("pursuer"), moves("evader"), 12, num_envs=4, progress=False)
    for records in (kept, lost):
        for r in records:
            shares = [r[c] for c in LINK_COLUMNS[:-1]]
            assert sum(shares) == pytest.approx(1.0)
    assert sum(r["stale_share"] for r in kept) > 0
    assert all(r["stale_share"] == 0 for r in lost)

    # uniform delays on 1..3: perceived ages average between 0 and 3 without stale links,
    # and stale links (age = delay + steps since arrival) raise the mean
    def mean_age(records):
        return np.mean([r["mean_age"] for r in records if r["mean_age"] is not None])

    assert 0 < mean_age(lost) < 3 and mean_age(kept) > mean_age(lost)


def test_a_snapshot_restores_the_kept_reports_and_the_episode_goes_on_exactly():
    """A checkpoint holds the channel's memory: an env restored from a snapshot taken
    mid-episode (links stale at that moment) continues exactly as the uninterrupted one."""
    import pickle

    moves = _moves(3, 90, seed=7)
    whole = BatchedPursuit(CHANNEL, 3)
    whole.reset(seed=[5, 6, 7])
    before = _run(whole, moves[:40])
    assert any((step[0] == STALE).any() for step in before)
    snap = pickle.loads(pickle.dumps(whole.snapshot()))
    assert snap["state"].report_arrival is not None
    after = _run(whole, moves[40:])
    resumed = BatchedPursuit(CHANNEL, 3)
    resumed.restore(snap)
    for a, b in zip(after, _run(resumed, moves[40:])):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


# -- delays longer than the episode ---------------------------------------------------

MAX_STEPS = 24


def play(config, B=3, steps=3 * MAX_STEPS):
    """Every output of `steps` steps of seeded random moves, as flat arrays."""
    env = BatchedPursuit(config, B)
    obs, info = env.reset(seed=[5, 6, 7][:B])
    rng = np.random.default_rng(2)
    out = [obs.pursuer, obs.evader, info["regime"], info["age"], env.state.history]
    for _ in range(steps):
        res = env.step(rng.integers(0, 9, (B, config.n_pursuers)), rng.integers(0, 13, (B, 1)))
        out += [res.obs.pursuer, res.obs.evader, res.pursuer_reward, res.evader_reward]
        out += [res.info["regime"], res.info["perceived_pos"], res.info["age"]]
        out += [env.state.history]
    return out


def test_the_history_is_bounded_by_the_episode():
    """tau=10**9 allocated a (B, 10**9 + 1, NE, 2) history (29.8 GiB): a delay longer
    than the episode never arrives, so the history keeps max_steps + 1 positions."""
    huge = EnvConfig(tau=10**9, max_steps=MAX_STEPS)
    assert huge.history_len == MAX_STEPS + 1
    geometric = EnvConfig(tau=3, tau_dist="geometric", tau_max=10**9, max_steps=MAX_STEPS)
    assert geometric.history_len == MAX_STEPS + 1
    for tau in (MAX_STEPS - 1, MAX_STEPS):
        assert EnvConfig(tau=tau, max_steps=MAX_STEPS).history_len == tau + 1
    assert batch_params([huge, EnvConfig(max_steps=200)], 2).history_len == MAX_STEPS + 1
    env = BatchedPursuit(huge, 2)
    env.reset(seed=0)
    assert env.state.history.shape == (2, MAX_STEPS + 1, 1, 2)


@pytest.mark.parametrize("tau", [MAX_STEPS - 1, MAX_STEPS, MAX_STEPS + 1, 10**9])
def test_a_bounded_history_plays_as_the_full_one(tau, monkeypatch):
    """At the thresholds: the bounded history gives what a history of tau + 1
    positions gives (10**9 compared with max_steps + 7, which behaves alike: never
    delayed), the last state's history aside when its length differs."""
    full = min(tau, MAX_STEPS + 7)
    config = EnvConfig(arena_size=(24, 24), tau=tau, max_steps=MAX_STEPS, scenario=2)
    reference = dataclasses.replace(config, tau=full)
    from crs_mujoco.game import params as params_module

    params_module._uniform.cache_clear()
    bounded = play(config)
    with monkeypatch.context() as patch:
        patch.setattr(EnvConfig, "history_len", property(lambda c: c.max_delay + 1))
        params_module._uniform.cache_clear()
        unbounded = play(reference)
    params_module._uniform.cache_clear()
    for a, b in zip(bounded, unbounded, strict=True):
        if a.ndim == 4 and a.shape != b.shape:  # the histories themselves: what they hold
            np.testing.assert_array_equal(a, b[:, : a.shape[1]])
            continue
        np.testing.assert_array_equal(a, b)
    regimes = np.concatenate([x.ravel() for x in bounded if x.dtype == np.int8])
    assert (regimes == DELAYED).any() == (tau <= MAX_STEPS)  # a delay of the episode arrives


def test_geometric_delays_beyond_the_episode_play_as_a_cap_just_beyond_it():
    """tau_max=10**9 under 'geometric': every delay longer than the episode is one that
    never arrives, so the run equals the one capped at max_steps + 1."""
    base = EnvConfig(arena_size=(24, 24), tau=6, tau_dist="geometric", max_steps=MAX_STEPS)
    huge = play(dataclasses.replace(base, tau_max=10**9))
    capped = play(dataclasses.replace(base, tau_max=MAX_STEPS + 1))
    for a, b in zip(huge, capped, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_snapshot_of_an_unbounded_history_restores_and_plays_on_exactly(monkeypatch):
    """A checkpoint written before the history was bounded (tau + 1 slots for a delay
    longer than the episode) is re-laid on restore: the run goes on as it would have."""
    from crs_mujoco.game import params as params_module

    configs = [
        EnvConfig(arena_size=(40, 40), tau=40, max_steps=MAX_STEPS, scenario=2),
        EnvConfig(arena_size=(40, 40), tau=3, max_steps=80, boundary="wall", rc=3, rd=12,
                  scenario=2),
        EnvConfig(arena_size=(40, 40), tau=30, tau_dist="geometric", tau_min=2, max_steps=50),
    ]
    rng = np.random.default_rng(4)
    moves = [(rng.integers(0, 9, (3, 2)), rng.integers(0, 13, (3, 1))) for _ in range(90)]
    for pa, _ in moves:  # env 1's pursuers hold still: its episode outlasts the snapshot
        pa[1] = 8

    def outputs(env, steps):
        out = []
        for pa, ea in steps:
            res = env.step(pa, ea)
            out += [res.obs.pursuer, res.pursuer_reward, res.info["regime"], res.info["age"]]
        return out

    with monkeypatch.context() as patch:  # the rule before the bound
        patch.setattr(EnvConfig, "history_len", property(lambda c: c.max_delay + 1))
        params_module._uniform.cache_clear()
        old = BatchedPursuit(configs, 3)
        old.reset(seed=[1, 2, 3])
        outputs(old, moves[:60])
        snap = old.snapshot()
        expected = outputs(old, moves[60:])
    params_module._uniform.cache_clear()
    assert snap["state"].history.shape[1] == 91  # the geometric cap, 3 tau, + 1
    assert snap["state"].t[1] >= 51  # env 1's slots differ between the two layouts
    new = BatchedPursuit(configs, 3)
    new.restore(snap)
    assert new.state.history.shape[1] == 51  # env 2's max_steps + 1
    got = outputs(new, moves[60:])
    for a, b in zip(got, expected, strict=True):
        np.testing.assert_array_equal(a, b)
    assert any((regime[1] == DELAYED).any() for regime in got[2::4])  # env 1 looked back
