"""The physical mode through `BatchedPursuit` (docs/rules.md: Physical mode): capture at a
substep, exit, the wall penalty, obstacles per episode, occlusion, starts, determinism."""

from dataclasses import replace

import numpy as np
import pytest
from tiny import tiny_preset

from crs_mujoco.game import core
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.moves import HOVER
from crs_mujoco.game.obstacles import point_clearance, segments_blocked
from crs_mujoco.game.sensor import FRESH, MISSING
from crs_mujoco.sim.batched import BatchedPursuit

EAST, WEST = 1, 3  # (2, 0) and (-2, 0) in both move tables
STIFF = dict(pursuer_max_force=1e4, evader_max_force=1e4)
WALLED = EnvConfig(dynamics="physical", boundary="wall")


def started(config, pursuers, evaders, num_envs=1):
    env = BatchedPursuit(config, num_envs)
    env.reset(seed=0)
    env.start_from(
        np.asarray(pursuers, float)[None].repeat(num_envs, 0),
        np.asarray(evaders, float)[None].repeat(num_envs, 0),
    )
    return env


def moves(env, pursuers, evaders):
    return np.array([pursuers] * env.num_envs), np.array([evaders] * env.num_envs)


@pytest.mark.parametrize("substeps", [6, 20])
@pytest.mark.parametrize("offset, caught", [(0.0, True), (0.49, True), (0.51, False)])
def test_capture_counts_crossing_paths_within_capture_radius_at_a_substep(offset, caught, substeps):
    """Head on at 2 m/s each, 3 m apart: after the step the two have crossed (1 m apart
    again, pursuer east of the evader), so only the substeps see them meet; the pair's
    closest approach is their lateral offset. With 6 substeps no substep ends nearer
    than 1/3 m along the track (0.59 m from each other at offset 0.49): the closest
    approach between substeps catches them all the same."""
    cfg = replace(
        WALLED, agent_contacts=False, capture_radius=0.5, physics_substeps=substeps, **STIFF
    )
    env = started(cfg, [[20, 50], [80, 80]], [[23, 50 + offset]])
    out = env.step(*moves(env, [EAST, HOVER], [WEST]))
    pos = out.info["pursuer_pos"][0, 0], out.info["evader_pos"][0, 0]
    assert pos[0][0] > pos[1][0]  # crossed
    assert bool(out.info["captured"][0, 0]) is caught
    assert out.info["pursuer_terms"]["reward/capture"][0, 0] == (100.0 if caught else 0.0)
    assert bool(out.info["success"][0]) is caught


@pytest.mark.parametrize("gap, caught", [(0.5, True), (0.5 + 2**-20, False)])
def test_capture_radius_is_inclusive_at_its_exact_edge(gap, caught):
    """Two bodies at rest exactly capture_radius apart (0.5 m: exact in floating point)
    are within it (<=); a hair farther is not."""
    cfg = replace(WALLED, agent_contacts=False, capture_radius=0.5, **STIFF)
    env = started(cfg, [[20, 50], [80, 80]], [[20, 50 + gap]])
    out = env.step(*moves(env, [HOVER, HOVER], [HOVER]))
    assert out.info["evader_pos"][0, 0, 1] == 50 + gap  # nobody moved
    assert bool(out.info["captured"][0, 0]) is caught


def test_closest_approach_against_dense_sampling():
    from crs_mujoco.sim.physical import closest_approach

    rng = np.random.default_rng(3)
    before, after = rng.normal(0, 2, (500, 2)), rng.normal(0, 2, (500, 2))
    s = np.linspace(0, 1, 20001)[:, None, None]
    dense = np.sqrt(((before + s * (after - before)) ** 2).sum(-1)).min(0)
    got = closest_approach(before, after)
    assert (got <= dense + 1e-12).all() and np.allclose(got, dense, atol=1e-6)
    assert closest_approach(np.array([1.0, 1.0]), np.array([1.0, 1.0])) == np.sqrt(2)


def test_the_grid_rule_would_not_capture_the_crossing_pair():
    """The same crossing in grid mode: cells are never shared, no capture (the physical
    rule is a different rule, not the grid's by another name)."""
    env = BatchedPursuit(EnvConfig(boundary="wall"), 1)
    env.reset(seed=0)
    env.start_from(np.array([[[20, 50], [80, 80]]]), np.array([[[23, 50]]]))
    out = env.step(*moves(env, [EAST, HOVER], [WEST]))
    assert not out.info["captured"].any()


def test_an_agent_leaves_play_when_its_centre_leaves_the_open_arena_and_holds_still():
    cfg = replace(WALLED, boundary="exit", **STIFF)
    env = started(cfg, [[1, 50], [50, 50]], [[80, 80]])
    out = env.step(*moves(env, [WEST, HOVER], [HOVER]))
    assert out.info["pursuer_pos"][0, 0, 0] < 0 and not out.info["pursuer_in_play"][0, 0]
    assert out.info["pursuer_left"][0, 0] and out.info["pursuer_blocked"][0, 0]
    penalty = -(cfg.rd - cfg.rc) / cfg.rc
    assert out.info["pursuer_terms"]["reward/boundary"][0, 0] == penalty
    left_at = out.info["pursuer_pos"][0, 0].copy()
    geom = env.dynamics.arenas._geom_of_agent[0, 0]
    assert env.dynamics.arenas.model.geom_contype[geom] == 0 == env.dynamics.arenas.model.geom_conaffinity[geom]
    for _ in range(3):
        out = env.step(*moves(env, [EAST, HOVER], [HOVER]))
        assert np.array_equal(out.info["pursuer_pos"][0, 0], left_at)
        assert out.pursuer_reward[0, 0] == 0.0


def test_the_wall_penalty_is_paid_in_the_steps_with_wall_contact_only():
    """From x = 3 heading west at the default force: the first step covers 1.5 m (no
    contact), the second runs into the west wall; back east, contact ends."""
    env = started(WALLED, [[3, 50], [50, 50]], [[80, 80]])
    penalty = -(WALLED.rd - WALLED.rc) / WALLED.rc
    blocked = []
    for move in (WEST, WEST, WEST, EAST, EAST, EAST):
        out = env.step(*moves(env, [move, HOVER], [HOVER]))
        hit = bool(out.info["pursuer_blocked"][0, 0])
        assert out.info["pursuer_terms"]["reward/boundary"][0, 0] == (penalty if hit else 0.0)
        blocked.append(hit)
        # the disc touches the wall exactly when its rim is within the contact margin of x = 0
        assert out.info["pursuer_pos"][0, 0, 0] > WALLED.body_radius - 0.01
    assert blocked[0] is False and blocked[1] is True and blocked[2] is True
    assert blocked[-1] is False and not any(out.info["pursuer_blocked"][0, 1:])


def test_starts_keep_every_disc_off_the_obstacles_and_match_grid_starts_without_them():
    for obstacles in ("pillars", "rooms", "random:12"):
        cfg = replace(WALLED, obstacles=obstacles)
        env = BatchedPursuit(cfg, 16)
        for seed in range(6):
            _, info = env.reset(seed=seed)
            for b in range(16):
                pos = np.concatenate([info["pursuer_pos"][b], info["evader_pos"][b]])
                assert np.array_equal(pos, np.rint(pos))  # lattice cells, as in grid mode
                assert (point_clearance(pos, env.obstacles(b)) > cfg.body_radius).all()
    grid, phys = (
        BatchedPursuit(EnvConfig(scenario=2), 8),
        BatchedPursuit(replace(WALLED, boundary="exit", scenario=2), 8),
    )
    g, p = grid.reset(seed=3)[1], phys.reset(seed=3)[1]
    assert np.array_equal(g["pursuer_pos"], p["pursuer_pos"])
    assert np.array_equal(g["evader_pos"], p["evader_pos"])


def test_random_obstacles_are_drawn_per_episode_from_its_seed():
    cfg = replace(WALLED, obstacles="random:5")
    a, b = BatchedPursuit(cfg, 3), BatchedPursuit(cfg, 3)
    a.reset(seed=11)
    b.reset(seed=11)
    first = [a.obstacles(i) for i in range(3)]
    assert first == [b.obstacles(i) for i in range(3)] and len(first[0]) == 5
    assert first[0] != first[1]  # each env its own episode, its own boxes
    a.reset()  # the next episode: new boxes
    assert a.obstacles(0) != first[0]
    single = BatchedPursuit(cfg, 1)
    single.reset(seed=[11])  # env 0 of a per-env seed list is this episode alone
    c = BatchedPursuit(cfg, 2)
    c.reset(seed=[5, 11])
    assert single.obstacles(0) == c.obstacles(1)


def test_an_obstacle_between_makes_the_link_missing_whatever_the_distance():
    """Pillar at (25, 25), radius 3: a pursuer at (20, 25) and an evader at (30, 25) are
    10 m apart (within rc) but the pillar is between them."""
    cfg = replace(WALLED, obstacles="pillars")
    env = started(cfg, [[20, 25], [27, 30]], [[30, 25]])
    regime = env.obs.perception.regime[0]
    assert regime[0, 0] == MISSING and regime[1, 0] != MISSING
    assert not env.obs.pursuer_aim.has_aim[0, 0]
    open_sight = started(replace(cfg, occlusion="none"), [[20, 25], [27, 30]], [[30, 25]])
    assert open_sight.obs.perception.regime[0, 0, 0] == FRESH
    # evaders see through obstacles unless occlude_evaders
    assert env.obs.evader_aim.target[0, 0] == 1  # the nearer, in sight or not
    far = started(cfg, [[20, 25], [20, 36]], [[30, 25]])
    assert far.obs.evader_aim.target[0, 0] == 0  # the nearer, behind the pillar
    hidden = started(replace(cfg, occlude_evaders=True), [[20, 25], [20, 36]], [[30, 25]])
    assert hidden.obs.evader_aim.target[0, 0] == 1  # the visible one, though farther


def test_sight_in_steps_agrees_with_the_geometry_on_random_maps():
    cfg = replace(WALLED, obstacles="random:10", n_pursuers=3, n_evaders=2, scenario=2)
    env = BatchedPursuit(cfg, 6)
    env.reset(seed=4)
    rng = np.random.default_rng(4)
    checked = blocked = 0
    for _ in range(60):
        out = env.step(rng.integers(0, 9, (6, 3)), rng.integers(0, 13, (6, 2)))
        for b in range(6):
            p, e = out.info["pursuer_pos"][b], out.info["evader_pos"][b]
            want = segments_blocked(p[:, None], e[None], env.obstacles(b))
            got = out.final_obs.perception.regime[b] == MISSING
            live = out.info["evader_in_play"][b][None].repeat(3, 0)
            # a blocked live link is missing; an unblocked one within rc is fresh
            assert (got[want & live]).all()
            dist = np.sqrt(((p[:, None] - e[None]) ** 2).sum(-1))
            near = ~want & live & (dist <= cfg.rc)
            assert (out.final_obs.perception.regime[b][near] == FRESH).all()
            checked += live.sum()
            blocked += (want & live).sum()
    assert checked > 500 and blocked > 20


def _play(env, steps, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        r = env.step(rng.integers(0, 9, (env.num_envs, 2)), rng.integers(0, 13, (env.num_envs, 1)))
        out.append(
            (
                r.info["pursuer_pos"].copy(),
                r.info["evader_pos"].copy(),
                r.pursuer_reward,
                r.info["done"],
                r.obs.pursuer,
            )
        )
    return out


def test_same_seed_and_actions_give_the_same_trajectory_and_batched_equals_alone():
    cfg = replace(WALLED, obstacles="random:4", scenario=2, max_steps=40)
    a, b = BatchedPursuit(cfg, 3), BatchedPursuit(cfg, 3)
    a.reset(seed=[7, 8, 9])
    b.reset(seed=[7, 8, 9])
    run_a, run_b = _play(a, 120, 0), _play(b, 120, 0)
    for x, y in zip(run_a, run_b):
        for u, v in zip(x, y):
            assert np.array_equal(u, v)
    alone = BatchedPursuit(cfg, 1)
    alone.reset(seed=[8])
    rng = np.random.default_rng(0)
    for step in run_a:
        pa, ea = rng.integers(0, 9, (3, 2)), rng.integers(0, 13, (3, 1))
        r = alone.step(pa[1:2], ea[1:2])
        np.testing.assert_allclose(r.info["pursuer_pos"][0], step[0][1], rtol=0, atol=1e-9)
        np.testing.assert_allclose(r.info["evader_pos"][0], step[1][1], rtol=0, atol=1e-9)
        assert r.info["done"][0] == step[3][1]


def test_snapshot_restore_continues_bit_for_bit():
    cfg = replace(WALLED, obstacles="random:3", scenario=2, max_steps=30)
    env = BatchedPursuit(cfg, 4)
    env.reset(seed=2)
    _play(env, 25, 1)
    snap = env.snapshot()
    after = _play(env, 50, 2)
    again = BatchedPursuit(cfg, 4)
    again.reset(seed=99)  # somewhere else entirely
    again.restore(snap)
    for x, y in zip(after, _play(again, 50, 2)):
        for u, v in zip(x, y):
            assert np.array_equal(u, v)


def test_paper_velocity_observation_appends_the_own_velocity():
    cfg = replace(WALLED, observation="paper+velocity")
    env = started(cfg, [[20, 50], [50, 50]], [[80, 80]])
    assert env.obs.pursuer.shape == (1, 2, cfg.pursuer_obs_dim) and cfg.pursuer_obs_dim == 6
    assert env.obs.evader.shape == (1, 1, cfg.evader_obs_dim) and cfg.evader_obs_dim == 8
    assert (env.obs.pursuer[0, :, -2:] == 0).all()  # at rest
    out = env.step(*moves(env, [EAST, HOVER], [HOVER]))
    vx = out.final_obs.pursuer[0, 0, -2]
    assert vx == pytest.approx(1.0, abs=1e-6)  # 4 N reach 2 m/s in half a step: 2 / MAX_MOVE
    assert out.final_obs.pursuer[0, 1, -2:].tolist() == [0.0, 0.0]
    assert core.State.__dataclass_fields__["pursuer_vel"].default is None


def test_excluded_cells_of_many_boxes_match_the_cell_by_cell_test():
    """The vectorised exclusion (random boxes, every reset) against the per-obstacle one
    and against `point_clearance` itself, boxes at the border and cell-aligned included."""
    from crs_mujoco.game.obstacles import random_boxes
    from crs_mujoco.game.starts import excluded_cells, excluded_cells_of_boxes

    rng = np.random.default_rng(2)
    cells = np.stack(np.meshgrid(np.arange(101), np.arange(101), indexing="ij"), -1)
    per = [random_boxes(rng.random((6, 4)), (100, 100)) for _ in range(12)]
    per.append(
        [
            {"shape": "box", "center": [3.0, 50.0], "half_size": [2.6, 1.0]},
            {"shape": "box", "center": [97.5, 97.5], "half_size": [2.5, 2.5]},
            {"shape": "box", "center": [50.0, 50.0], "half_size": [2.0, 3.0]},
            {"shape": "box", "center": [20.4, 80.6], "half_size": [1.0, 1.0]},
            {"shape": "box", "center": [60.0, 10.0], "half_size": [4.6, 1.0]},
            {"shape": "box", "center": [80.0, 30.0], "half_size": [1.0, 1.0]},
        ]
    )
    centre = np.array([[o["center"] for o in items] for items in per])
    half = np.array([[o["half_size"] for o in items] for items in per])
    for radius in (0.3, 0.4, 0.5, 1.0):
        got = excluded_cells_of_boxes(centre, half, (100, 100), radius)
        for e, items in enumerate(per):
            want = point_clearance(cells, items) <= radius
            assert np.array_equal(got[e], want) and np.array_equal(
                excluded_cells(items, (100, 100), radius), want
            )
    assert got.any() and not got.all()


def _physical_traces(config, episodes=2, seed=5):
    from crs_mujoco.record.trace import EpisodeRecorder

    env = BatchedPursuit(config, 2)
    env.reset(seed=seed)
    recorder = EpisodeRecorder(lambda b, ep: ep < 2, lambda b, ep: {"env": b})
    recorder.start(env)
    while len(recorder.finished) < episodes:
        obs = env.obs
        pa, ea = env.rule_actions()
        recorder.record(env, obs, pa, ea, env.step(pa, ea))
    return recorder.pop_finished()[:episodes]


def test_physical_logs_keep_float_positions_and_obstacles_and_verify_exactly(tmp_path):
    import dataclasses

    from crs_mujoco.record.mcap.reader import read_log
    from crs_mujoco.record.mcap.scene import scene_update
    from crs_mujoco.record.mcap.verify import verify_log
    from crs_mujoco.record.mcap.writer import write_log

    cfg = replace(WALLED, obstacles="random:6", scenario=2, max_steps=60)
    traces = _physical_traces(cfg)
    path = write_log(tmp_path / "physical.mcap", traces)
    contents = read_log(path)
    assert len(contents.traces) == len(traces) > 0
    for got, want in zip(contents.traces, traces, strict=True):
        assert got.obstacles == want.obstacles and len(got.obstacles) == 6
        assert len(got.frames) == len(want.frames) > 1
        for a, b in zip(got.frames, want.frames, strict=True):
            assert a.pursuer_pos.dtype == np.float64
            assert np.array_equal(a.pursuer_pos, b.pursuer_pos)  # floats round-trip exactly
            assert np.array_equal(a.evader_pos, b.evader_pos)
    assert any(not np.array_equal(f.evader_pos, np.rint(f.evader_pos)) for f in traces[0].frames)
    assert verify_log(contents) == []
    # the scene: one entity per obstacle, and each link says whether an obstacle blocks it
    blocked_seen = set()
    for trace in traces:
        for t in range(len(trace.frames)):
            scene = scene_update(trace, t, t * 10**9, trail=5)
            ids = [e.id for e in scene.entities]
            assert [i for i in ids if i.startswith("obstacle/")] == [
                f"obstacle/{n}" for n in range(6)
            ]
            for e in scene.entities:
                for m in e.metadata:
                    if m.key.startswith("blocked/"):
                        blocked_seen.add(m.value)
    assert blocked_seen <= {"true", "false"} and "false" in blocked_seen
    # a box on pursuer 0's link at t = 0 blocks it: the scene says so
    trace = traces[0]
    mid = (trace.frames[0].pursuer_pos[0] + trace.frames[0].evader_pos[0]) / 2
    box = {"shape": "box", "center": mid.tolist(), "half_size": [0.25, 0.25]}
    walled = dataclasses.replace(trace, obstacles=[*trace.obstacles, box])

    def blocked_flags(tr):
        return {
            e.id: {m.key: m.value for m in e.metadata}["blocked/evader_0"]
            for e in scene_update(tr, 0, 0, trail=5).entities
            if e.id.endswith("/sensor")
        }

    assert blocked_flags(trace)["pursuer_0/sensor"] == "false"
    assert blocked_flags(walled)["pursuer_0/sensor"] == "true"
    # a log whose obstacles differ from what its seed draws diverges at once
    moved = [dict(o) for o in trace.obstacles]
    moved[0]["center"] = [moved[0]["center"][0] + 1.0, moved[0]["center"][1]]
    bad = dataclasses.replace(trace, obstacles=moved)
    found = verify_log(read_log(write_log(tmp_path / "bad.mcap", [bad])))
    assert [d.what for d in found] == ["obstacles"] and found[0].t == 0


PHYSICAL_RUN = tiny_preset(
    """
dynamics = "physical"
boundary = "wall"
obstacles = "random:3"
arena_size = [30, 30]
max_steps = 20
scenario = 2
""",
    evader="crs-dqn",
)


def test_a_killed_physical_training_finishes_exactly_as_an_uninterrupted_one(tmp_path):
    """Both sides learning among random obstacles: a run stopped after 3 episodes and
    resumed from its checkpoint (MuJoCo's integration state, the obstacles and the
    bodies out of play inside it) writes the episodes and summary of an uninterrupted one."""
    import json

    import torch

    from crs_mujoco.experiments import checkpoints, runs
    from crs_mujoco.experiments import presets as preset_files
    from crs_mujoco.files import provenance, write_json
    from crs_mujoco.learn.trainer import Trainer

    preset = tmp_path / "physical-tiny.toml"
    preset.write_text(PHYSICAL_RUN)
    run = preset_files.build_run(preset_files.load_preset(str(preset)))
    whole = tmp_path / "whole"
    runs.train(run, whole, provenance(), progress=False)
    out = tmp_path / "killed"
    trainer = Trainer(run)
    while len(trainer.records) < 3:
        assert trainer.advance()
    write_json(out / "config.json", {"run": run.to_dict(), **provenance()})
    checkpoints.save(out / "checkpoint.pt", trainer.state_dict())
    summary = runs.train(run, out, provenance(), progress=False)
    assert (out / "episodes.csv").read_text() == (whole / "episodes.csv").read_text()
    assert summary == json.loads((whole / "summary.json").read_text())
    a = torch.load(out / "policy.pt", weights_only=False)["networks"]["pursuer"]
    b = torch.load(whole / "policy.pt", weights_only=False)["networks"]["pursuer"]
    assert all(torch.equal(a[k], b[k]) for k in b)


def test_the_pettingzoo_render_draws_the_episodes_obstacles():
    from crs_mujoco.sim.pettingzoo import PursuitEnv

    cfg = replace(WALLED, obstacles="rooms")
    with_obstacles = PursuitEnv(cfg, render_mode="rgb_array")
    with_obstacles.reset(seed=1)
    drawn = with_obstacles.render().astype(int)
    renderer = with_obstacles._renderer
    # a point on the rooms map's vertical inner wall, away from its doorways
    wall = next(o for o in with_obstacles.obstacles() if o["half_size"][0] < o["half_size"][1])
    c, row = np.rint(renderer.pixel([wall["center"]])[0]).astype(int)
    open_arena = PursuitEnv(replace(WALLED), render_mode="rgb_array")
    open_arena.reset(seed=1)
    plain = open_arena.render().astype(int)
    assert plain[row, c].min() > 200 and (plain[row, c] - drawn[row, c]).min() > 30
    with_obstacles.close()
    open_arena.close()
