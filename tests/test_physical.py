"""The physical dynamics (sim/physical.py): inertia, the stiff limit, walls, determinism."""

import numpy as np
import pytest

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.sim.physical import PhysicalArenas

WALLED = EnvConfig(boundary="wall", dynamics="physical")


def walled(**knobs) -> EnvConfig:
    return EnvConfig(boundary="wall", dynamics="physical", **knobs)


START = np.array([[20.0, 20.0], [40.0, 40.0], [60.0, 60.0]])  # 2 pursuers, 1 evader


def held(force: float, steps: int, move=(2, 0)) -> np.ndarray:
    """Per-step x displacement of pursuer 0 holding `move` from rest."""
    arenas = PhysicalArenas(walled(pursuer_max_force=force, evader_max_force=force), 1)
    arenas.set_positions(START[None])
    moves = np.zeros((1, 3, 2), dtype=np.int64)
    moves[0, 0] = move
    xs = [20.0]
    for _ in range(steps):
        pos, _, _ = arenas.step(moves)
        xs.append(pos[0, 0, 0])
    return np.diff(xs)


def test_from_rest_a_held_move_covers_less_at_first_and_converges_to_it():
    steps = held(4.0, 5)
    assert 0 < steps[0] < 2 and steps[-1] == pytest.approx(2.0, abs=1e-6)
    slow = held(1.0, 5)
    assert slow[0] < steps[0] and slow[1] < 2 - 1e-3  # a lower force limit converges later
    assert slow[-1] == pytest.approx(2.0, abs=1e-6)
    # a = F / m: with 4 N on 1 kg the body reaches 2 m/s in 0.5 s, so the first step
    # covers 0.5 * 2 * 0.5 + 2 * 0.5 = 1.5 m in continuous time; MuJoCo's Euler step
    # (velocity first, then position) over n substeps of dt = 1 / n gives exactly
    # dt * sum_k min(4 k dt, 2): 1.6 m at 10 substeps, 1.55 at 20
    n = WALLED.physics_substeps
    dt = 1.0 / n
    euler = dt * sum(min(4 * k * dt, 2.0) for k in range(1, n + 1))
    assert steps[0] == pytest.approx(euler, abs=1e-9)
    assert abs(euler - 1.5) <= 2 * dt  # the discretisation error shrinks with dt


def test_the_stiff_limit_follows_the_grid_trajectory():
    """With a force limit of 10 kN the controller's force kv (v_target - v), kv = mass /
    substep, is never clipped, so the body reaches each commanded velocity within the
    first substep, and MuJoCo's Euler step (velocity, then position) moves it by that
    velocity from the first substep on: the physical trajectory is the grid's, up to
    rounding. Tolerance 1e-9 m over 30 random moves with no contact (measured: 3e-13 m
    at 10 substeps, 6e-13 m at 20)."""
    rng = np.random.default_rng(4)
    arenas = PhysicalArenas(walled(pursuer_max_force=1e4, evader_max_force=1e4), 1)
    arenas.set_positions(START[None])
    grid = START.copy()
    worst = 0.0
    for _ in range(30):
        moves = rng.integers(-1, 2, (1, 3, 2))
        pos, _, _ = arenas.step(moves)
        grid += moves[0]
        worst = max(worst, float(np.abs(pos[0] - grid).max()))
    assert worst <= 1e-9
    # with the default force limit the same moves are not followed: inertia is felt
    arenas = PhysicalArenas(walled(), 1)
    arenas.set_positions(START[None])
    rng, grid, worst = np.random.default_rng(4), START.copy(), 0.0
    for _ in range(30):
        moves = rng.integers(-1, 2, (1, 3, 2))
        pos, _, _ = arenas.step(moves)
        grid += moves[0]
        worst = max(worst, float(np.abs(pos[0] - grid).max()))
    assert worst > 0.1


def test_walls_stop_bodies_and_flag_the_steps_with_contact():
    arenas = PhysicalArenas(WALLED, 1)
    arenas.set_positions(np.array([[[3.0, 50.0], [40.0, 40.0], [60.0, 60.0]]]))
    moves = np.zeros((1, 3, 2), dtype=np.int64)
    moves[0, 0] = (-2, 0)
    flags, xs = [], []
    for _ in range(6):
        pos, _, touched = arenas.step(moves)
        flags.append(touched[0].tolist())
        xs.append(pos[0, 0, 0])
    radius = 0.4
    assert min(xs) > radius - 0.03  # soft contact: the disc at most 3 cm into the wall
    assert flags[-1] == [True, False, False] and not any(f[1] or f[2] for f in flags)
    assert not flags[0][0]  # the first step ends short of the wall


def test_capture_distance_is_the_closest_over_the_substeps_and_paths_cross():
    arenas = PhysicalArenas(
        walled(pursuer_max_force=1e4, evader_max_force=1e4, agent_contacts=False), 1
    )
    # pursuer 0 and the evader swap places head on: their paths cross mid-step
    arenas.set_positions(np.array([[[50.0, 50.0], [10.0, 10.0], [52.0, 50.0]]]))
    moves = np.array([[[2, 0], [0, 0], [-2, 0]]])
    pos, closest, _ = arenas.step(moves)
    assert closest.shape == (1, 2, 1)
    assert closest[0, 0, 0] < 0.25 and pos[0, 0, 0] > 51.5  # they met inside the step
    # pursuer 1 is 57 m away: no capture is possible in the step, so its pair is not
    # followed (inf); a pair within reach gets its true closest approach
    assert closest[0, 1, 0] == np.inf
    arenas.set_positions(np.array([[[50.0, 50.0], [48.0, 56.0], [52.0, 50.0]]]))
    _, closest, _ = arenas.step(np.array([[[0, 0], [0, 0], [0, 0]]]))
    assert closest[0, 1, 0] == pytest.approx(np.hypot(4, 6), abs=1e-9)


def test_same_moves_give_the_same_trajectory_and_a_batch_equals_its_envs_alone():
    rng = np.random.default_rng(8)
    moves = rng.integers(-2, 3, (15, 2, 3, 2))
    starts = np.array([START, START + 5.0])

    def run(n_envs, envs):
        arenas = PhysicalArenas(WALLED, n_envs)
        arenas.set_positions(starts[envs])
        return np.stack([arenas.step(m[envs])[0] for m in moves])

    both = run(2, [0, 1])
    assert np.array_equal(both, run(2, [0, 1]))
    np.testing.assert_allclose(both[:, 1:], run(1, [1]), rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"physics_substeps": 0}, "physics_substeps=0 is invalid"),
        # 2 m a substep at the longest move: more than the 0.4 m radius
        (
            {"physics_substeps": 5},
            r"physics_substeps=5 is invalid: too few for body_radius=0.4: "
            r"the fastest body travels 0.4 m a substep.*use >= 6",
        ),
        ({"pursuer_max_force": 0.0}, "pursuer_max_force=0.0 is invalid"),
        ({"evader_max_force": float("inf")}, "evader_max_force=inf is invalid"),
        ({"body_radius": 0.51}, r"body_radius=0.51 is invalid: expected <= 0.5"),
        (
            {"capture_radius": 0.79},
            r"capture_radius=0.79 is invalid: expected >= 2 \* body_radius = 0.8",
        ),
        ({"obstacles": "random:0"}, r"EnvConfig.obstacles='random:0' is invalid"),
        ({"obstacles": "forest"}, r"'pillars', 'rooms'"),
        ({"occlusion": "partial"}, r"occlusion='partial' is invalid"),
        ({"agent_contacts": 1}, r"agent_contacts=1 is invalid: expected True or False"),
    ],
)
def test_bad_physical_knobs_name_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        walled(**kwargs)


def test_physical_knobs_are_accepted_at_their_edges():
    """The smallest substeps that keep a substep's travel under the radius (6 at 0.4 m),
    a capture radius of exactly two body radii, and the largest body radius."""
    assert walled(physics_substeps=6).physics_substeps == 6
    assert walled(capture_radius=0.8).capture_radius == 0.8
    assert walled(body_radius=0.5).body_radius == 0.5


def test_physical_knobs_need_the_physical_mode_and_its_substeps_default():
    assert walled().physics_substeps == 10 and EnvConfig().physics_substeps == 1
    assert walled(capture_radius=0.5, agent_contacts=False).capture_radius == 0.5
    for knobs in (
        {"obstacles": "pillars"},
        {"body_radius": 0.3},
        {"agent_contacts": False},
        {"observation": "paper+velocity"},
    ):
        name = next(iter(knobs))
        with pytest.raises(ValueError, match=rf"EnvConfig.{name}=.* needs dynamics='physical'"):
            EnvConfig(**knobs)


def test_no_collision_sphere_sinks_into_a_wall_or_another_body_over_long_random_episodes():
    """Checked after every substep: a collision sphere (the body's radius less the margin)
    never overlaps a wall's face or another sphere by more than the contact margin, and
    the arenas' bodies stay in their own arenas."""
    import mujoco

    rng = np.random.default_rng(2)
    config = walled(n_pursuers=3, n_evaders=2, pursuer_max_force=20.0, evader_max_force=20.0)
    arenas = PhysicalArenas(config, 3)
    starts = rng.uniform(5, 95, (3, 5, 2))
    arenas.set_positions(starts)
    sphere = arenas.radii.max() - arenas.margin  # every body of this config: 0.4 m
    # the margin is the longest travel in one substep (2 m a step)
    assert arenas.margin == pytest.approx(2.0 / config.physics_substeps)
    assert sphere == pytest.approx(config.body_radius - arenas.margin)
    worst_wall = worst_pair = np.inf
    for _ in range(300):
        target = rng.integers(-2, 3, (3, 5, 2)) / arenas.period_s
        for _ in range(arenas.substeps):
            force = np.clip(arenas.kv * (target - arenas.qvel), -arenas.max_force, arenas.max_force)
            arenas.ctrl[...] = force / arenas.max_force
            mujoco.mj_step(arenas.model, arenas.data)
            pos = arenas.qpos
            worst_wall = min(
                worst_wall, float((pos - sphere).min()), float((100 - sphere - pos).min())
            )
            gaps = np.sqrt(((pos[:, :, None] - pos[:, None]) ** 2).sum(-1)) + np.eye(5) * 1e9
            worst_pair = min(worst_pair, float(gaps.min()) - 2 * sphere)
    assert worst_wall > -arenas.margin and worst_pair > -arenas.margin
    assert ((arenas.qpos > 0) & (arenas.qpos < 100)).all()  # every body in its own arena


def test_the_wall_flags_are_those_of_mujocos_contact_list(monkeypatch):
    """`step`'s wall flags come from the positions at each substep's start; they must be
    exactly the agents that MuJoCo's contact list has against a wall geom in some substep,
    over long random episodes that keep bodies pressed on walls and in corners, with
    agents out of play (no contacts) among them and an env without walls in the batch."""
    import dataclasses

    import mujoco

    from crs_mujoco.game.params import batch_params

    config = walled(n_pursuers=3, n_evaders=2, pursuer_max_force=20.0, evader_max_force=20.0)
    configs = [config, config, dataclasses.replace(config, boundary="exit")]
    arenas = PhysicalArenas(batch_params(configs, 3), 3)
    rng = np.random.default_rng(5)
    arenas.set_positions(rng.uniform(1, 6, (3, 5, 2)))  # near the south-west corner
    names = [arenas.model.geom(g).name or "" for g in range(arenas.model.ngeom)]
    walls = np.array(["/wall_" in name for name in names])
    agent_of = arenas._agent_of_geom
    seen = np.zeros(3 * 5, dtype=bool)
    real_step = mujoco.mj_step

    def step_and_record(model, data, *args):
        real_step(model, data, *args)
        geoms = data.contact.geom[: data.ncon]
        for g0, g1 in geoms:
            if walls[g0] and agent_of[g1] >= 0:
                seen[agent_of[g1]] = True
            if walls[g1] and agent_of[g0] >= 0:
                seen[agent_of[g0]] = True

    monkeypatch.setattr(mujoco, "mj_step", step_and_record)
    touched_steps, out = 0, np.zeros((3, 5), dtype=bool)
    for t in range(400):
        if t % 50 == 25:  # some agents out of play (captured, say); exits stay out
            arenas.freeze(out | (rng.random((3, 5)) < 0.3))
        seen[:] = False
        moves = rng.integers(-2, 3, (3, 5, 2))
        moves[:, :, :] = np.where(rng.random((3, 5, 1)) < 0.6, -np.abs(moves), moves)
        pos, _, touched = arenas.step(moves)
        out[2] |= ((pos[2] <= 0) | (pos[2] >= 100)).any(-1)  # env 2's exits leave play
        arenas.freeze(arenas._frozen | out)
        assert np.array_equal(touched.reshape(-1), seen), t
        touched_steps += int(touched.any())
    assert touched_steps > 100  # the episodes did press on the walls
    assert not touched[2].any()  # no walls in env 2


# -- obstacles ---------------------------------------------------------------------------
BOXES = [
    {"shape": "box", "center": [50.0, 50.0], "half_size": [5.0, 5.0]},
    {"shape": "disc", "center": [20.0, 70.0], "radius": 3.0},
]


def test_sight_in_the_tiled_model_agrees_with_the_geometry_env_by_env():
    from crs_mujoco.game.obstacles import random_boxes, segments_blocked

    rng = np.random.default_rng(6)
    config = walled(n_pursuers=3, n_evaders=2)
    per_env = [random_boxes(rng.random((6, 4)), (100, 100)) for _ in range(4)]
    arenas = PhysicalArenas(config, 4, obstacles=per_env)
    checked = blocked = 0
    for _ in range(10):
        for b in range(4):  # new obstacles for every env, as at a reset
            arenas.set_obstacles(b, random_boxes(rng.random((6, 4)), (100, 100)))
        arenas.set_positions(rng.uniform(1, 99, (4, 5, 2)))
        got = arenas.sight_blocked()
        for b in range(4):
            pos = arenas.qpos[b]
            want = segments_blocked(pos[:3, None], pos[None, 3:], arenas.obstacles(b))
            assert np.array_equal(got[b], want)
            checked += want.size
            blocked += int(want.sum())
    assert checked == 240 and 0.1 < blocked / checked < 0.9


def test_obstacles_stop_bodies_at_their_faces_and_move_with_set_obstacles():
    arenas = PhysicalArenas(WALLED, 1, obstacles=[BOXES])
    assert arenas.obstacles(0) == BOXES
    arenas.set_positions(np.array([[[30.0, 50.0], [20.0, 60.0], [90.0, 90.0]]]))
    moves = np.array([[[2, 0], [0, 2], [0, 0]]])
    for _ in range(12):
        pos, _, touched = arenas.step(moves)
    # the box's west face at x = 45, the disc's south point at y = 67: each body's disc
    # ends touching it, within a centimetre (soft contact)
    assert abs(pos[0, 0, 0] - (45 - 0.4)) < 0.01
    assert abs(pos[0, 1, 1] - (67 - 0.4)) < 0.01
    assert not touched[0, 0]  # an obstacle is not a wall: no boundary penalty
    # moved away, the box no longer stops the pursuer, and sight follows it
    arenas.set_obstacles(0, [dict(BOXES[0], center=[80.0, 20.0]), BOXES[1]])
    assert not arenas.sight_blocked()[0, 0, 0]
    for _ in range(3):
        pos, _, _ = arenas.step(moves)
    assert pos[0, 0, 0] > 49


def test_obstacles_of_other_shapes_or_counts_are_refused():
    arenas = PhysicalArenas(WALLED, 2, obstacles=[BOXES, BOXES])
    with pytest.raises(
        ValueError, match=r"shapes \['disc', 'box'\]; this model holds \['box', 'disc'\]"
    ):
        arenas.set_obstacles(1, BOXES[::-1])
    with pytest.raises(ValueError, match=r"expected one list per env \(2\), got 1"):
        PhysicalArenas(WALLED, 2, obstacles=[BOXES])
    with pytest.raises(ValueError, match=r"obstacles\[0\]\[1\].radius=-1 is invalid"):
        PhysicalArenas(WALLED, 1, obstacles=[[BOXES[0], dict(BOXES[1], radius=-1)]])
    assert PhysicalArenas(WALLED, 1).sight_blocked().shape == (1, 2, 1)


# -- scale ----------------------------------------------------------------------------


@pytest.mark.parametrize("size", [(169, 169), (170, 170), (199, 199), (400, 30)])
def test_arenas_of_every_size_build_and_step(size):
    """An arena of 170 cells or more (199 reported) failed with KeyError 'block_0/env_0/top':
    the camera's extent was written into a physical model, which has no camera."""
    from crs_mujoco.sim.batched import BatchedPursuit

    env = BatchedPursuit(EnvConfig(dynamics="physical", arena_size=size, rc=4, rd=8), 2)
    env.reset(seed=0)
    out = env.step(*env.rule_actions())
    assert out.info["pursuer_pos"].shape == (2, 2, 2)


def crowd(arenas: PhysicalArenas, rounds: int = 12) -> None:
    """Drive every agent into the arena's south-west corner, into each other and the walls."""
    n = arenas.config.n_agents
    for _ in range(rounds):
        arenas.step(np.full((arenas.num_envs, n, 2), -2))


@pytest.mark.parametrize(
    "config",
    [
        walled(arena_size=(12, 12), n_pursuers=4, n_evaders=3),
        walled(obstacles="rooms", n_pursuers=4, n_evaders=3),
    ],
    ids=["crowded-corner", "rooms"],
)
def test_the_arena_holds_every_contact_with_room_to_spare(config):
    """MuJoCo's own guess for the arena grew with the square of the model (27 GB at 4096
    grid envs, and the allocation failed); the arena is now sized for what a step can
    need: the broad phase's pairs, every possible contact, the solver's stack. A crowd
    of 7 agents in a corner (and in the rooms map) uses less than half of it."""
    from crs_mujoco.sim.obstacle_maps import load_map

    items = load_map("rooms", config.arena_size) if config.obstacles == "rooms" else []
    arenas = PhysicalArenas(config, 8, obstacles=[items] * 8)
    start = np.array([[2.0 + 2 * i, 2.0 + (i % 2)] for i in range(7)])
    if items:
        start += 40.0  # in the middle room's doorways
    arenas.set_positions(np.broadcast_to(start, (8, 7, 2)).copy())
    crowd(arenas)
    assert arenas.data.maxuse_con >= 8 * 7  # every agent in contact
    assert arenas.data.maxuse_arena < arenas.model.narena / 2


def test_an_arena_too_small_for_the_contacts_is_an_error_not_a_dropped_contact(
    monkeypatch, tmp_path
):
    """MuJoCo only warns when contacts or constraints do not fit, and drops them: the
    physical step raises instead of going on with a wrong step."""
    from crs_mujoco.sim import mjcf as physics

    monkeypatch.chdir(tmp_path)  # where MuJoCo may write its MUJOCO_LOG.TXT

    monkeypatch.setattr(physics, "ARENA_BASE", 16_000)  # room for the stack, not the contacts
    monkeypatch.setattr(physics, "CONTACT_BYTES", 0)
    monkeypatch.setattr(physics, "PHYSICAL_STACK_PER_DOF", 0)
    arenas = PhysicalArenas(walled(arena_size=(12, 12), n_pursuers=4, n_evaders=3), 1)
    arenas.set_positions(np.array([[[2.0 + 2 * i, 2.0 + (i % 2)] for i in range(7)]]))
    with pytest.raises(RuntimeError, match="arena of .* bytes was too small for the contacts"):
        crowd(arenas)


def test_a_physical_model_beyond_the_broad_phase_is_refused_before_it_is_built():
    """MuJoCo's broad phase packs two body ids into one int: 65535 bodies at most (9363
    walled arenas of 7). Refused with a one-line error before any arena is composed."""
    import time

    from crs_mujoco.sim.mjcf import build_model

    began = time.perf_counter()
    with pytest.raises(ValueError, match="65535") as err:
        build_model(WALLED, 9363, physical=True)
    assert "\n" not in str(err.value) and time.perf_counter() - began < 5
