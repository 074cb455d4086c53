"""Obstacles (docs/rules.md: Obstacles): validation and the geometric line-of-sight test,
at its edges and against dense sampling of random segments."""

import numpy as np
import pytest
from random_maps import random_map

from crs_mujoco.game.obstacles import check_obstacle, point_clearance, segments_blocked

BOX = {"shape": "box", "center": [5.0, 5.0], "half_size": [1.0, 1.0]}  # [4, 6] x [4, 6]
DISC = {"shape": "disc", "center": [5.0, 5.0], "radius": 1.0}
EPS = 1e-9


@pytest.mark.parametrize(
    "a, b, blocked",
    [
        ((0, 5), (10, 5), True),  # straight through
        ((0, 6), (10, 6), False),  # along the top face: touching does not block
        ((0, 6 - EPS), (10, 6 - EPS), True),  # just inside the face
        ((0, 6 + EPS), (10, 6 + EPS), False),
        ((4, 8), (8, 4), False),  # through the corner (6, 6) only
        ((4, 8 - EPS), (8, 4 - EPS), True),  # a hair inside the corner
        ((0, 5), (4, 5), False),  # ends on the face
        ((0, 5), (4 + EPS, 5), True),  # ends a hair inside
        ((0, 5), (3.9, 5), False),  # stops short
        ((5, 0), (5, 10), True),  # vertical, through
        ((4, 0), (4, 10), False),  # vertical, along the west face
        ((3, 3), (3, 3), False),  # a point outside
    ],
)
def test_a_box_blocks_only_segments_through_its_interior(a, b, blocked):
    assert segments_blocked(np.array(a, float), np.array(b, float), [BOX]) == blocked
    assert segments_blocked(np.array(b, float), np.array(a, float), [BOX]) == blocked


@pytest.mark.parametrize(
    "a, b, blocked",
    [
        ((0, 5), (10, 5), True),
        ((0, 6), (10, 6), False),  # tangent
        ((0, 6 - 1e-6), (10, 6 - 1e-6), True),
        ((0, 5), (4, 5), False),  # ends on the circle
        ((0, 5), (4.001, 5), True),
        ((2, 2), (3, 3), False),
    ],
)
def test_a_disc_blocks_only_segments_through_its_interior(a, b, blocked):
    assert segments_blocked(np.array(a, float), np.array(b, float), [DISC]) == blocked


def test_no_obstacle_blocks_nothing_and_shapes_broadcast():
    a = np.zeros((3, 4, 2))
    b = np.full((4, 2), 10.0)
    assert segments_blocked(a, b, []).shape == (3, 4) and not segments_blocked(a, b, []).any()
    assert segments_blocked(a, b, [BOX]).all()  # the diagonal (0, 0) -> (10, 10)


def _dense(a, b, obstacles, n=4001):
    """Independent check: does any of n points along the segment lie strictly inside?"""
    t = np.linspace(0, 1, n)[:, None]
    p = a + t * (b - a)
    inside = np.zeros(n, bool)
    for o in obstacles:
        c = np.array(o["center"])
        if o["shape"] == "box":
            h = np.array(o["half_size"])
            inside |= (np.abs(p - c) < h).all(-1)
        else:
            inside |= ((p - c) ** 2).sum(-1) < o["radius"] ** 2
    return inside.any()


def _margin(a, b, o):
    """How far the segment is from touching the obstacle's boundary only (ambiguous for
    sampling): |distance from the segment to the centre minus the size|, roughly."""
    c = np.array(o["center"])
    d = b - a
    t = np.clip(np.dot(c - a, d) / max(np.dot(d, d), 1e-12), 0, 1)
    gap = np.linalg.norm(a + t * d - c)
    size = o["radius"] if o["shape"] == "disc" else min(o["half_size"])
    big = o["radius"] if o["shape"] == "disc" else np.linalg.norm(o["half_size"])
    return min(abs(gap - size), abs(gap - big))


def test_random_maps_agree_with_dense_sampling():
    rng = np.random.default_rng(3)
    checked = blocked = 0
    for _ in range(40):
        obstacles = random_map(rng, most=5)
        a = rng.uniform(0, 100, (50, 2))
        b = rng.uniform(0, 100, (50, 2))
        got = segments_blocked(a, b, obstacles)
        for i in range(50):
            if min(_margin(a[i], b[i], o) for o in obstacles) < 0.05:
                continue  # too close to an edge for sampling to decide
            assert got[i] == _dense(a[i], b[i], obstacles), (a[i], b[i], obstacles)
            checked += 1
            blocked += bool(got[i])
    assert checked > 1500 and 0.1 < blocked / checked < 0.9  # both answers are exercised


def test_clearance_is_the_distance_to_the_nearest_obstacle():
    p = np.array([[8.0, 5.0], [5.0, 5.0], [8.0, 8.0]])
    np.testing.assert_allclose(point_clearance(p, [BOX]), [2.0, 0.0, np.sqrt(8)])
    np.testing.assert_allclose(point_clearance(p, [DISC]), [2.0, 0.0, np.sqrt(18) - 1])
    assert point_clearance(p, []).tolist() == [np.inf] * 3


@pytest.mark.parametrize(
    "item, match",
    [
        ("box", "expected a dict"),
        ({"shape": "triangle"}, r"shape='triangle' is invalid"),
        ({"shape": "box", "center": [1, 2]}, r"half_size=None is invalid"),
        ({"shape": "box", "center": [1, 2], "half_size": [1, 0]}, "numbers > 0"),
        ({"shape": "disc", "center": [1], "radius": 1}, r"center=\[1\] is invalid"),
        ({"shape": "disc", "center": [1, float("nan")], "radius": 1}, "finite numbers"),
        ({"shape": "disc", "center": [1, 2], "radius": -1}, r"radius=-1 is invalid"),
        (
            {"shape": "disc", "center": [1, 2], "radius": 1, "height": 2},
            r"unknown field\(s\) \['height'\]",
        ),
    ],
)
def test_bad_obstacles_name_the_field(item, match):
    with pytest.raises(ValueError, match=match):
        check_obstacle(item, "obstacles[0]")


def test_obstacles_are_normalised_to_floats():
    assert check_obstacle({"shape": "disc", "center": [1, 2], "radius": 3}) == {
        "shape": "disc",
        "center": [1.0, 2.0],
        "radius": 3.0,
    }


# -- maps and random boxes --------------------------------------------------------------
def test_the_shipped_maps_load_as_obstacles_that_fit_the_arena():
    from crs_mujoco.sim.obstacle_maps import load_map, map_names

    assert map_names() == ["pillars", "rooms"]
    pillars, rooms = load_map("pillars", (100, 100)), load_map("rooms", (100, 100))
    assert len(pillars) == 9 and {o["shape"] for o in pillars} == {"disc"}
    assert {o["radius"] for o in pillars} == {3.0}
    assert len(rooms) == 6 and {o["shape"] for o in rooms} == {"box"}
    for o in pillars + rooms:
        assert check_obstacle(o) == o
    # rooms: the inner walls block, the doorways (x or y in 20..28 and 72..80) do not
    a = np.array([[25.0, 25.0], [10.0, 10.0], [24.0, 10.0], [10.0, 76.0]])
    b = np.array([[75.0, 75.0], [10.0, 90.0], [24.0, 90.0], [90.0, 76.0]])
    assert segments_blocked(a, b, rooms).tolist() == [True, True, False, False]
    # pillars: the middle row's line passes through three pillars, the line between rows none
    assert segments_blocked(np.array([1.0, 50.0]), np.array([99.0, 50.0]), pillars)
    assert not segments_blocked(np.array([1.0, 37.5]), np.array([99.0, 37.5]), pillars)


def test_maps_that_do_not_fit_or_do_not_exist_are_clear_errors(tmp_path, monkeypatch):
    from crs_mujoco import resources
    from crs_mujoco.sim import obstacle_maps

    with pytest.raises(ValueError, match=r"geom 'pillar_se' does not fit in the 60 x 60 arena"):
        obstacle_maps.load_map("pillars", (60, 60))
    with pytest.raises(
        ValueError, match=r"unknown obstacle map 'maze': the maps are \['pillars', 'rooms'\]"
    ):
        obstacle_maps.load_map("maze", (100, 100))
    bad = {
        "sphere": '<geom name="ball" type="sphere" size="1"/>',
        "unnamed": '<geom type="box" size="1 1 1"/>',
        "body": '<body name="b"><geom name="g" type="box" size="1 1 1"/></body>',
    }
    for name, body in bad.items():
        (tmp_path / f"obstacles_{name}.xml").write_text(
            f"<mujoco><worldbody>{body}</worldbody></mujoco>"
        )
    monkeypatch.setattr(resources, "models_dir", lambda: tmp_path)
    obstacle_maps._read.cache_clear()
    try:
        with pytest.raises(ValueError, match=r"geom 'ball': type 'sphere' is not an obstacle"):
            obstacle_maps.load_map("sphere", (100, 100))
        with pytest.raises(ValueError, match="every geom of a map must be named"):
            obstacle_maps.load_map("unnamed", (100, 100))
        with pytest.raises(ValueError, match="geoms only, no bodies"):
            obstacle_maps.load_map("body", (100, 100))
    finally:
        obstacle_maps._read.cache_clear()


def test_random_boxes_come_from_their_uniforms_and_keep_off_the_boundary():
    from crs_mujoco.game.obstacles import RANDOM_HALF_SIZE, RANDOM_MARGIN, bounds, random_boxes

    u = np.random.default_rng(5).random((500, 4))
    boxes = random_boxes(u, (100, 60))
    assert len(boxes) == 500 and random_boxes(u, (100, 60)) == boxes
    half = np.array([b["half_size"] for b in boxes])
    assert half.min() >= RANDOM_HALF_SIZE[0] and half.max() < RANDOM_HALF_SIZE[1]
    box = np.array([bounds(b) for b in boxes])
    assert box[:, :2].min() >= RANDOM_MARGIN - 1e-9
    assert (box[:, 2] <= 100 - RANDOM_MARGIN + 1e-9).all() and (
        box[:, 3] <= 60 - RANDOM_MARGIN + 1e-9
    ).all()
    # the extremes of the uniforms reach the extremes of the ranges
    lo, hi = (
        random_boxes(np.zeros((1, 4)), (100, 100))[0],
        random_boxes(np.full((1, 4), 1 - 1e-12), (100, 100))[0],
    )
    assert lo["half_size"] == [1.0, 1.0] and lo["center"] == [3.0, 3.0]
    assert hi["center"][0] == pytest.approx(100 - RANDOM_MARGIN - 5.0)


@pytest.mark.parametrize(
    "value, parsed",
    [
        ("none", ("none", None)),
        ("rooms", ("map", "rooms")),
        ("random:1", ("random", 1)),
        ("random:32", ("random", 32)),
    ],
)
def test_the_obstacles_knob_takes_none_a_map_or_random_n(value, parsed):
    from crs_mujoco.game.obstacles import parse_obstacles

    assert parse_obstacles(value, ["pillars", "rooms"]) == parsed


@pytest.mark.parametrize(
    "value", ["random:0", "random:33", "random:", "random:2.5", "maze", "", None, 3]
)
def test_a_bad_obstacles_value_lists_what_is_allowed(value):
    from crs_mujoco.game.obstacles import parse_obstacles

    with pytest.raises(
        ValueError,
        match=r"obstacles=.* is invalid: expected 'none', a map \('pillars', 'rooms'\) or 'random:N' with 1 <= N <= 32",
    ):
        parse_obstacles(value, ["pillars", "rooms"])


def test_an_episodes_random_obstacles_depend_on_its_seed_only():
    from crs_mujoco.game.obstacles import episode_obstacles
    from crs_mujoco.game.streams import episode_keys

    keys = episode_keys(np.array([7, 7, 8]), np.array([0, 0, 0]), np.array([0, 1, 0]))
    batch = episode_obstacles(keys, 3, (100, 100))
    assert len(batch) == 3 and all(len(b) == 3 for b in batch)
    alone = episode_obstacles(keys[1:2], 3, (100, 100))
    assert alone[0] == batch[1]  # the same episode alone or in a batch
    assert batch[0] != batch[1] and batch[0] != batch[2]  # another episode, another seed
    # more boxes keep the first ones: box k depends on its own draws only
    assert episode_obstacles(keys, 5, (100, 100))[0][:3] == batch[0]


def test_the_envs_report_their_obstacles_none_under_the_grid_rules():
    from crs_mujoco.game.config import EnvConfig
    from crs_mujoco.sim.batched import BatchedPursuit
    from crs_mujoco.sim.pettingzoo import PursuitEnv

    batch = BatchedPursuit([EnvConfig(), EnvConfig(boundary="wall")], 2)
    assert batch.obstacles(0) == [] and batch.obstacles(1) == []
    for bad in (2, -1, 1.5, "0"):
        with pytest.raises(
            ValueError, match=r"env_index=.* is invalid: expected an integer in 0..1"
        ):
            batch.obstacles(bad)
    env = PursuitEnv(EnvConfig())
    env.reset(seed=0)
    assert env.obstacles() == []
