"""Ego routes, lane paths and the drivable area of a built scenario."""

from __future__ import annotations

import numpy as np
import pytest

from envs.road import DrivableArea, LanePath, road_map

pytestmark = pytest.mark.sumo


def test_routes_paths_and_drivable(scenario_dir):
    rm = road_map(scenario_dir)
    assert len(rm.routes) == 12 and rm.origin_arms == [1, 2, 3, 4]
    for r in rm.routes:
        p = rm.path(r.edges)
        assert any(ln.startswith(":C_") for ln in p.lane_ids)
        s0, s1 = rm.junction_span(p)
        assert 0 < s0 < s1 < p.length_m
        # the centre line is on the road everywhere
        s = np.arange(0.0, p.length_m, 1.0)
        assert rm.drivable.distance_outside_m(p.point_at(s)).max() <= 0.2
    far = rm.drivable.distance_outside_m(np.array([[500.0, 500.0], [0.0, 0.0]]))
    assert far[0] > 100 and far[1] == 0.0


def test_lane_path_projection():
    p = LanePath.from_points(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]))
    assert p.length_m == 20.0
    s, lat = p.project(np.array([[5.0, 1.0], [11.0, 5.0]]))
    np.testing.assert_allclose(s, [5.0, 15.0])
    np.testing.assert_allclose(lat, [1.0, -1.0])
    assert p.project_near(np.array([11.0, 5.0]), 12.0, 20.0) == pytest.approx((15.0, -1.0))
    np.testing.assert_allclose(p.point_at(np.array([25.0])), [[10.0, 15.0]])


def test_drivable_from_polygons():
    d = DrivableArea.from_polygons(
        [np.array([[0, 0], [10, 0], [10, 4], [0, 4]], float)], np.array([[0, 0], [10, 4]], float)
    )
    out = d.distance_outside_m(np.array([[5.0, 2.0], [5.0, 7.0]]))
    assert out[0] == 0.0 and out[1] == pytest.approx(3.0, abs=0.3)


def test_project_near_equals_reference():
    rng = np.random.default_rng(0)
    for _ in range(400):
        p = LanePath.from_points(np.cumsum(rng.uniform(-3, 6, (int(rng.integers(2, 40)), 2)), 0))
        for _ in range(5):
            q = rng.uniform(-20, 120, 2)
            lo = float(rng.uniform(-20, p.length_m + 5))
            hi = lo + float(rng.uniform(-3, 30))
            assert p.project_near(q, lo, hi) == p.project_near_reference(q, lo, hi)


def _junction_connections():
    """A lane along +x ending at x = 0 (lane "in_1" of edge "in"), and three connections
    from that edge: straight on (arm 3), left (arm 2, to +y) and right (arm 4, to -y), the
    right one from the other lane "in_0"."""
    from envs.road import Connection

    def conn(frm, to, arm, pts):
        return Connection(frm, to, arm, LanePath.from_points(np.array(pts, float)))

    lane = LanePath.from_points(np.array([[-60.0, 0.0], [0.0, 0.0]]), ("in_1",))
    conns = (
        conn("in_1", "s_1", 3, [[0, 0], [40, 0]]),
        conn("in_1", "l_1", 2, [[0, 0], [8, 2], [12, 8], [12, 40]]),
        conn("in_0", "r_0", 4, [[0, 0], [4, -2], [6, -6], [6, -40]]),
    )
    return lane, conns


def test_sample_exits_follow_the_nearest_connection_past_the_lane_end():
    from envs.road import sample_exits

    lane, conns = _junction_connections()
    t = np.arange(1, 41) * 0.1
    x = -20.0 + 8.0 * t  # 12 m past the lane's end at 4 s
    straight = np.stack([x, 0.1 * t], -1)
    left = np.stack([np.minimum(x, 12.0), np.where(x > 0, 0.8 * x, 0.0)], -1)
    right = np.stack([np.minimum(x, 6.0), np.where(x > 0, -0.9 * x, 0.0)], -1)
    change = np.stack([x, -2.0 * t], -1)  # leaves its lane sideways before the end
    short = np.stack([-30.0 + 4.0 * t, 0.0 * t], -1)  # never reaches the end
    arms = sample_exits(lane, 3.2, conns, np.stack([straight, left, right, change, short]))
    np.testing.assert_array_equal(arms, [3, 2, 4, -1, -1])
    assert (sample_exits(lane, 3.2, (), straight[None]) == -1).all()


def test_keep_through_junction_follows_the_connection_of_the_lane():
    from envs.road import Connection, keep_through_junction, keep_to_lane

    lane, conns = _junction_connections()
    t = np.arange(1, 41) * 0.1
    x = -20.0 + 8.0 * t  # 12 m past the lane's end (x = 0) at 4 s
    wob = 0.4 * np.sin(3.0 * t)
    left = np.stack([np.minimum(x, 12.0) + wob, np.where(x > 0, 0.8 * x, 0.0) + wob], -1)
    straight = np.stack([x, 0.1 * t + wob], -1)
    right = np.stack([np.minimum(x, 6.0), np.where(x > 0, -0.9 * x, 0.0)], -1)  # lane in_0's
    far = np.stack([np.minimum(x, 2.0), np.where(x > 0, 6.0 * x, 0.0)], -1)  # no way out
    xy = np.stack([left, straight, right, far])
    now = np.array([-20.0, 0.3])  # 0.3 m left of the lane's centre
    out = keep_through_junction(lane, 3.2, conns, xy, now)
    before = keep_to_lane(lane, 3.2, xy, now)
    on = x < 0.0
    np.testing.assert_allclose(out[:, on], before[:, on])  # the approach: keep_to_lane's
    for k, c in ((0, conns[1]), (1, conns[0])):  # through the junction on its own connection
        s, lat = c.path.project(out[k, ~on])
        inside = s < c.path.length_m - 1e-6
        assert inside.sum() >= 10
        np.testing.assert_allclose(lat[inside], 0.3, atol=1e-6)  # at the offset it has now
        s_model, _ = c.path.project(xy[k, ~on])
        np.testing.assert_allclose(s[inside], s_model[inside], atol=0.5)  # the model's progress
    np.testing.assert_allclose(out[2:], before[2:])  # another lane's turn, and none: kept
    # a connection path that ends: the last step's shift after it, so the sample stays whole
    short = (Connection("in_1", "s_1", 3, LanePath.from_points(np.array([[0.0, 0], [5, 0]]))),)
    out = keep_through_junction(lane, 3.2, short, straight[None], now)[0]
    end = np.flatnonzero(x >= 5.0)
    np.testing.assert_allclose(np.diff(out[end], axis=0), np.diff(straight[end], axis=0), atol=1e-9)


def test_keep_in_junction_moves_the_samples_near_its_connection_onto_it():
    from envs.road import keep_in_junction

    _, conns = _junction_connections()
    c = conns[1]  # the left turn: (0, 0) (8, 2) (12, 8) (12, 40)
    s = np.linspace(2.0, 30.0, 40)
    wobble = c.path.point_at(s) + 0.5 * np.stack([np.sin(s), np.cos(s)], -1)
    away = np.stack([2.0 + s, -s], -1)  # to the right, nowhere near it
    now = c.path.point_at(1.5) + np.array([0.0, 0.2])
    out = keep_in_junction(c, 3.2, np.stack([wobble, away]), now)
    _, lat0 = c.path.project(now)
    got_s, lat = c.path.project(out[0])
    np.testing.assert_allclose(lat, float(lat0), atol=0.1)  # (offset corners project nearer)
    np.testing.assert_allclose(got_s, c.path.project(wobble)[0], atol=0.2)  # the model's progress
    np.testing.assert_array_equal(out[1], away)


def test_connections_from_edge_of_a_built_net(scenario_dir):
    rm = road_map(scenario_dir)
    edge = sorted(e for e in rm.net.edges if e.endswith("_in"))[0]
    conns = rm.connections_from_edge(edge)
    arm = rm.zones.arm_of_edge(edge)
    assert sorted(c.exit_arm for c in conns) == sorted(set(range(1, 5)) - {arm})  # 3 ways on
    for c in conns:
        end = rm.lane_path(c.from_lane).xy_m[-1]
        np.testing.assert_allclose(c.path.xy_m[0], end)  # from the lane's end ...
        out = rm.lane_path(c.to_lane)
        s, lat = out.project(c.path.xy_m[-1])  # ... onto its outgoing lane, 20 m along
        assert abs(float(lat)) < 1e-6 and float(s) == pytest.approx(20.0)
        assert rm.zones.arm_of_edge(c.to_lane.rsplit("_", 1)[0]) == c.exit_arm
    assert rm.connections_from_edge("no-such-edge") == ()
    for c in conns:  # each runs along its internal lanes, as connections_via finds it
        assert c.via_lanes and all(v.startswith(":") for v in c.via_lanes)
        for v in c.via_lanes:
            assert any(d is c for d in rm.connections_via(v.rsplit("_", 1)[0]))
    assert rm.connections_via(edge) == () and rm.connections_via("no-such-edge") == ()
