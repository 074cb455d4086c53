"""The tiled MuJoCo model (`crs_mujoco.sim.mjcf`) and the grid-exact dynamics
(`crs_mujoco.sim.grid`)."""

from __future__ import annotations

import itertools
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from crs_mujoco import EnvConfig
from crs_mujoco.sim.grid import GridDynamics
from crs_mujoco.sim.mjcf import (
    TILE_BLOCK,
    TOP_CAMERA,
    agent_names,
    build_model,
    env_spec,
    tile_origins,
)

CFG = EnvConfig(arena_size=(30, 20), n_pursuers=3, n_evaders=2)
OBJECTS = {
    "body": "nbody",
    "geom": "ngeom",
    "joint": "njnt",
    "camera": "ncam",
    "light": "nlight",
    "actuator": "nu",
    "material": "nmat",
    "site": "nsite",
}


def names(model, kind):
    return [getattr(model, kind)(i).name for i in range(getattr(model, OBJECTS[kind]))]


def prefix(b: int) -> str:
    return f"block_{b // TILE_BLOCK}/env_{b}/"


@pytest.fixture(scope="module", params=["exit", "wall"])
def tiled(request) -> GridDynamics:
    return GridDynamics(replace(CFG, boundary=request.param), 5)


# -- composition ----------------------------------------------------------------------


def test_every_element_is_named_uniquely_and_belongs_to_one_env(tiled):
    model = tiled.model
    for kind in OBJECTS:
        all_names = names(model, kind)
        if kind == "body":
            assert all_names[0] == "world"
            all_names = all_names[1:]
        assert all(all_names), f"unnamed {kind}"
        assert len(set(all_names)) == len(all_names), f"duplicate {kind} names"
        for name in all_names:
            assert any(name.startswith(prefix(b)) for b in range(5)), name


def test_num_envs_arenas_each_with_its_agents(tiled):
    model = tiled.model
    geoms = names(model, "geom")
    for b in range(5):
        assert f"{prefix(b)}floor" in geoms
        assert model.camera(f"{prefix(b)}{TOP_CAMERA}").id >= 0
        for agent in agent_names(CFG):
            assert f"{prefix(b)}{agent}/sphere" in geoms
    assert sum(n.endswith("/floor") for n in geoms) == 5
    assert sum(n.endswith("/sphere") for n in geoms) == 5 * CFG.n_agents
    assert model.ncam == model.nlight == 5


def test_envs_beyond_one_tile_block_are_named_in_the_next_block():
    model = GridDynamics(EnvConfig(arena_size=(10, 10)), TILE_BLOCK + 1).model
    assert model.geom(f"block_1/env_{TILE_BLOCK}/floor").id >= 0
    assert model.joint(f"block_1/env_{TILE_BLOCK}/evader_0/y").id >= 0
    assert sum(n.endswith("/floor") for n in names(model, "geom")) == TILE_BLOCK + 1


def test_joint_layout_is_two_slide_joints_per_agent_in_agent_order(tiled):
    model = tiled.model
    n = CFG.n_agents
    assert model.njnt == model.nq == model.nv == 5 * n * 2
    assert (model.jnt_type == mujoco.mjtJoint.mjJNT_SLIDE).all()
    order = agent_names(CFG)
    for b, (j, agent), (axis, joint) in itertools.product(
        range(5), enumerate(order), enumerate(("x", "y"))
    ):
        jnt = model.joint(f"{prefix(b)}{agent}/{joint}")
        expected = (b * n + j) * 2 + axis
        assert jnt.qposadr[0] == expected and jnt.dofadr[0] == expected
        np.testing.assert_array_equal(model.jnt_axis[jnt.id], np.eye(3)[axis])
    assert tiled.qpos.shape == (5, n, 2)
    assert np.shares_memory(tiled.qpos, tiled.data.qpos)


def test_pursuers_and_evaders_have_different_colours(tiled):
    model = tiled.model

    def rgba(b, agent):
        return tuple(model.geom_rgba[model.geom(f"{prefix(b)}{agent}/sphere").id])

    pursuer_colours = {rgba(b, f"pursuer_{i}") for b in range(5) for i in range(3)}
    evader_colours = {rgba(b, f"evader_{k}") for b in range(5) for k in range(2)}
    assert len(pursuer_colours) == 1 and len(evader_colours) == 1
    assert pursuer_colours != evader_colours
    assert model.geom_matid[model.geom(f"{prefix(0)}pursuer_0/sphere").id] == -1


def test_walls_exist_only_with_the_wall_boundary():
    for boundary, count in (("exit", 0), ("wall", 4)):
        model = GridDynamics(replace(CFG, boundary=boundary), 3).model
        geoms = names(model, "geom")
        for b in range(3):
            walls = [g for g in geoms if g.startswith(f"{prefix(b)}wall_")]
            assert len(walls) == count
            # The drawn boundary lines are there in both modes and never collide.
            for side in ("south", "north", "west", "east"):
                g = model.geom(f"{prefix(b)}boundary_{side}")
                assert g.contype[0] == 0 and g.conaffinity[0] == 0


def test_walls_stand_on_the_arena_edges():
    physics = GridDynamics(replace(CFG, boundary="wall"), 2)
    model, data = physics.model, physics.data
    mujoco.mj_forward(model, data)
    L, W = CFG.arena_size
    origin = physics.world_origin()[1]
    box = {}
    for side in ("south", "north", "west", "east"):
        g = model.geom(f"{prefix(1)}wall_{side}").id
        box[side] = (data.geom_xpos[g][:2] - origin, model.geom_size[g][:2])
    # Inner faces on x = 0, x = L, y = 0, y = W; every lattice cell of play is inside.
    assert box["west"][0][0] + box["west"][1][0] == pytest.approx(0.0)
    assert box["east"][0][0] - box["east"][1][0] == pytest.approx(L)
    assert box["south"][0][1] + box["south"][1][1] == pytest.approx(0.0)
    assert box["north"][0][1] - box["north"][1][1] == pytest.approx(W)


@pytest.mark.parametrize("side", [20, 169, 170, 400])
def test_the_top_camera_frames_arenas_of_every_size(side):
    """MuJoCo refuses fovy >= 180 in an MJCF whatever the projection: an arena of 170
    cells or more (framed by 1.06 * 170 > 180 m) keeps a valid fovy in its MJCF and gets
    its true extent in the compiled model, which the renderer reads; below 170 the MJCF
    frames the arena itself, as it always did."""
    cfg = EnvConfig(arena_size=(side, side // 2 + 2), rc=2.0, rd=4.0)
    extent = side * 1.06
    mjcf_fovy = float(env_spec(cfg).camera(TOP_CAMERA).fovy)
    model = build_model(cfg, 3)
    fovy = [float(model.camera(f"{prefix(b)}{TOP_CAMERA}").fovy[0]) for b in range(3)]
    assert fovy == pytest.approx([extent] * 3)
    if extent < 180:
        assert mjcf_fovy == pytest.approx(extent)
    else:
        assert mjcf_fovy < 180


def test_top_camera_is_orthographic_per_env_and_frames_its_arena(tiled):
    model, data = tiled.model, tiled.data
    mujoco.mj_forward(model, data)
    L, W = CFG.arena_size
    origins = tiled.world_origin()
    for b in range(5):
        name = tiled.camera_name(b)
        assert name == f"{prefix(b)}{TOP_CAMERA}"
        cam = model.camera(name)
        assert model.cam_projection[cam.id] == mujoco.mjtProjection.mjPROJ_ORTHOGRAPHIC
        # Orthographic fovy is the vertical extent in metres: the whole arena fits.
        assert model.cam_fovy[cam.id] >= max(L, W)
        np.testing.assert_allclose(data.cam_xpos[cam.id][:2], origins[b] + [L / 2, W / 2])
        assert data.cam_xpos[cam.id][2] > 0
        # Looking straight down: the camera's -z axis is the world's -z.
        np.testing.assert_allclose(data.cam_xmat[cam.id].reshape(3, 3)[:, 2], [0, 0, 1], atol=1e-12)


# -- tiling ---------------------------------------------------------------------------


def static_boxes(physics: GridDynamics, b: int) -> np.ndarray:
    """World-frame (x0, y0, x1, y1) of every floor, boundary and wall geom of env b."""
    model, data = physics.model, physics.data
    out = []
    for g in range(model.ngeom):
        name = model.geom(g).name
        if not name.startswith(prefix(b)) or name.endswith("/sphere"):
            continue
        c, h = data.geom_xpos[g][:2], model.geom_size[g][:2]
        out.append((*(c - h), *(c + h)))
    return np.array(out)


@pytest.mark.parametrize("num_envs", [2, 5, 7])
def test_arenas_do_not_overlap(num_envs):
    cfg = replace(CFG, boundary="wall")
    physics = GridDynamics(cfg, num_envs)
    mujoco.mj_forward(physics.model, physics.data)
    L, W = cfg.arena_size
    origins = tile_origins(num_envs, cfg.arena_size)
    np.testing.assert_array_equal(physics.world_origin(), origins)
    boxes = []
    for b in range(num_envs):
        bx = static_boxes(physics, b)
        boxes.append((bx[:, 0].min(), bx[:, 1].min(), bx[:, 2].max(), bx[:, 3].max()))
        # Each env's arena (floor) covers [0, L] x [0, W] from its own origin.
        floor = physics.model.geom(f"{prefix(b)}floor").id
        np.testing.assert_allclose(physics.data.geom_xpos[floor][:2], origins[b] + [L / 2, W / 2])
    for a, b in itertools.combinations(range(num_envs), 2):
        # Origins are at least an arena apart along some axis.
        gap = np.abs(origins[a] - origins[b])
        assert gap[0] >= L or gap[1] >= W
        A, Bb = boxes[a], boxes[b]
        disjoint = A[2] < Bb[0] or Bb[2] < A[0] or A[3] < Bb[1] or Bb[3] < A[1]
        assert disjoint, (a, b, A, Bb)


def test_bodies_sit_at_their_env_origin_plus_qpos():
    physics = GridDynamics(CFG, 4)
    rng = np.random.default_rng(0)
    pos = rng.integers(1, 20, size=(4, CFG.n_agents, 2))
    physics.set_positions(pos)
    np.testing.assert_array_equal(physics.qpos, pos)
    mujoco.mj_forward(physics.model, physics.data)
    origins = physics.world_origin()
    for b, (j, agent) in itertools.product(range(4), enumerate(agent_names(CFG))):
        body = physics.model.body(f"{prefix(b)}{agent}/body").id
        np.testing.assert_allclose(physics.data.xpos[body][:2], origins[b] + pos[b, j])


# -- grid-exact dynamics --------------------------------------------------------------


@pytest.mark.parametrize("substeps", [1, 3, 4])
def test_advance_returns_old_position_plus_displacement_through_mj_step(substeps):
    cfg = replace(CFG, physics_substeps=substeps)
    physics = GridDynamics(cfg, 3)
    assert physics.period_s == pytest.approx(1.0)
    assert physics.model.opt.timestep == pytest.approx(1.0 / substeps)
    rng = np.random.default_rng(substeps)
    pos = rng.integers(-3, 40, size=(3, cfg.n_agents, 2))
    physics.set_positions(pos)
    time0 = physics.data.time
    for n in range(1, 21):
        disp = rng.integers(-2, 3, size=pos.shape)
        new = physics.advance(disp)
        assert new.dtype == np.int64 and new.shape == pos.shape
        np.testing.assert_array_equal(new, pos + disp)
        # The bodies really moved, by MuJoCo integration, and nothing else changed.
        np.testing.assert_allclose(physics.qpos, pos + disp, atol=1e-6)
        assert (physics.qvel == 0).all()
        assert physics.data.time == pytest.approx(time0 + n * physics.period_s, abs=1e-9)
        pos = new
        physics.set_positions(pos)


def test_advance_with_zero_displacement_keeps_every_body_in_place():
    physics = GridDynamics(CFG, 2)
    pos = np.arange(2 * CFG.n_agents * 2).reshape(2, CFG.n_agents, 2)
    physics.set_positions(pos)
    np.testing.assert_array_equal(physics.advance(np.zeros_like(pos)), pos)
    assert physics.data.time == pytest.approx(1.0)


def test_advance_moves_only_the_bodies_it_is_told_to():
    physics = GridDynamics(CFG, 3)
    pos = np.full((3, CFG.n_agents, 2), 10)
    physics.set_positions(pos)
    disp = np.zeros_like(pos)
    disp[1, 2] = (2, -1)
    new = physics.advance(disp)
    expected = pos.copy()
    expected[1, 2] = (12, 9)
    np.testing.assert_array_equal(new, expected)


def test_grid_dynamics_disables_forces_and_contacts():
    model = GridDynamics(replace(CFG, boundary="wall"), 2).model
    flags = model.opt.disableflags
    for bit in ("mjDSBL_GRAVITY", "mjDSBL_CONTACT", "mjDSBL_ACTUATION", "mjDSBL_CONSTRAINT"):
        assert flags & int(getattr(mujoco.mjtDisableBit, bit))
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER


def test_tiled_model_keeps_the_arena_visual_settings():
    """The tiled model renders like the arena MJCF: its headlight and shadow settings."""
    arena = env_spec(EnvConfig())
    arena.compile()
    model = build_model(EnvConfig(), 3)
    light = arena.visual.headlight
    np.testing.assert_array_equal(
        model.vis.headlight.ambient, np.asarray(light.ambient, np.float32)
    )
    np.testing.assert_array_equal(
        model.vis.headlight.diffuse, np.asarray(light.diffuse, np.float32)
    )
    np.testing.assert_array_equal(
        model.vis.headlight.specular, np.asarray(light.specular, np.float32)
    )
    assert model.vis.quality.shadowsize == arena.visual.quality.shadowsize == 0


def test_the_grid_arena_grows_linearly_with_the_envs():
    """MuJoCo's default arena grew with the square of the model (1.8 GB at 1024 envs,
    27 GB at 4096: 'Could not allocate memory' from 4,080 envs). The grid dynamics
    needs only its stack, linear in the dofs: sized so, and it suffices."""
    small, large = (GridDynamics(CFG, n) for n in (16, 256))
    assert large.model.narena < 4 << 20  # 2.6 MB here: 256 envs of 5 agents
    grown = (large.model.narena - (1 << 20)) / (small.model.narena - (1 << 20))
    assert grown == pytest.approx(16.0, rel=0.05)
    for physics in (small, large):
        physics.advance(np.ones((physics.num_envs, CFG.n_agents, 2), dtype=np.int64))
        assert 0 < physics.data.maxuse_arena < physics.model.narena / 2
