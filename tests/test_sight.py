"""MuJoCo ray-cast line of sight (sim/sight.py) against the exact geometric test
(game/obstacles.py): random maps, pairs exactly on edges, agents that never block."""

import mujoco
import numpy as np
import pytest
from random_maps import random_map

from crs_mujoco.game.obstacles import segments_blocked
from crs_mujoco.sim.sight import SIGHT_MARGIN, rays_blocked, sight_model

BOX = {"shape": "box", "center": [5.0, 5.0], "half_size": [1.0, 1.0]}
DISC = {"shape": "disc", "center": [15.0, 5.0], "radius": 1.0}


def cast(obstacles, a, b):
    model = sight_model(obstacles)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return rays_blocked(model, data, np.asarray(a, float), np.asarray(b, float))


def test_ray_casts_agree_with_the_geometry_on_random_maps():
    rng = np.random.default_rng(11)
    agree = total = blocked = 0
    for _ in range(30):
        obstacles = random_map(rng, most=6)
        a = rng.uniform(0, 100, (3, 2))
        b = rng.uniform(0, 100, (20, 2))
        got = cast(obstacles, a, b)
        want = segments_blocked(a[:, None], b[None], obstacles)
        agree += int((got == want).sum())
        total += got.size
        blocked += int(want.sum())
    # a disagreement needs a segment within SIGHT_MARGIN of an edge: none in 1800 random pairs
    assert agree == total and total == 1800 and 0.1 < blocked / total < 0.9


@pytest.mark.parametrize(
    "a, b, blocked",
    [
        ((0, 5), (10, 5), True),
        ((0, 6), (10, 6), False),  # along the box's top face
        ((4, 8), (8, 4), False),  # through its corner only
        ((0, 5), (4, 5), False),  # ends on its face
        ((0, 5), (4.5, 5), True),  # ends inside
        ((10, 6), (20, 6), False),  # tangent to the disc
        ((10, 5), (20, 5), True),
        ((0, 5), (0, 5), False),  # no segment
        ((0, 0), (3, 3), False),  # short of everything
    ],
)
def test_pairs_on_the_edges_are_answered_as_the_exact_rule_answers(a, b, blocked):
    assert segments_blocked(np.array(a, float), np.array(b, float), [BOX, DISC]) == blocked
    assert cast([BOX, DISC], [a], [b])[0, 0] == blocked


def test_within_the_margin_of_an_edge_a_segment_reads_as_clear():
    inside = 6 - SIGHT_MARGIN / 2  # inside the box by half the margin
    assert segments_blocked(np.array([0, inside]), np.array([10, inside]), [BOX])
    assert not cast([BOX], [(0, inside)], [(10, inside)])[0, 0]
    deeper = 6 - 10 * SIGHT_MARGIN
    assert cast([BOX], [(0, deeper)], [(10, deeper)])[0, 0]


def test_one_call_casts_every_pursuer_to_every_evader_and_bodies_never_block():
    xml = (
        "<mujoco><worldbody>"
        '<geom name="sight_0" type="box" pos="5 5 0" size="1 1 0.5" group="4" contype="0" conaffinity="0"/>'
        '<body name="agent" pos="2.5 5 0"><geom type="cylinder" size="0.4 0.2"/></body>'
        "</worldbody></mujoco>"
    )
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    a = np.array([[0.0, 5.0], [0.0, 9.0]])
    b = np.array([[10.0, 5.0], [3.5, 5.0], [10.0, 9.0]])
    got = rays_blocked(model, data, a, b)
    # the agent's body (x 2.1..2.9 at y = 5) lies on the first two rays of pursuer 0; the
    # second crosses it and ends before the box (x 4..6), so only the box blocks
    assert got.tolist() == [[True, False, False], [False, False, False]]
    assert rays_blocked(sight_model([]), data, a, b).shape == (2, 3)


def test_per_env_sight_models_answer_as_each_env_alone_and_follow_moved_obstacles():
    from crs_mujoco.game.obstacles import random_boxes
    from crs_mujoco.sim.sight import SightModels

    rng = np.random.default_rng(12)
    per_env = [random_boxes(rng.random((5, 4)), (100, 100)) for _ in range(4)]
    models = SightModels(per_env)
    a = rng.uniform(0, 100, (4, 3, 2))
    b = rng.uniform(0, 100, (4, 2, 2))
    b[0, 0] = a[0, 0]  # a pursuer on its evader
    got = models.blocked(a, b)
    assert got.shape == (4, 3, 2) and not got[0, 0, 0] and got.any() and not got.all()
    for g in range(4):
        assert np.array_equal(got[g], cast(per_env[g], a[g], b[g]))
        assert np.array_equal(got[g], segments_blocked(a[g][:, None], b[g][None], per_env[g]))
    moved = random_boxes(rng.random((5, 4)), (100, 100))
    models.set(2, moved)
    assert np.array_equal(models.blocked(a, b)[2], cast(moved, a[2], b[2]))
