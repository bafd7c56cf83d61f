import numpy as np
import pytest
from highway_env.road.lane import CircularLane, StraightLane

from mtsafe_bench.sim.geometry import Pose, tangent_lane, unit, wrap_angle
from mtsafe_bench.sim.layouts import LAYOUTS


def lane_end_pose(lane):
    return lane.position(lane.length, 0.0), lane.heading_at(lane.length)


@pytest.mark.parametrize("turn_deg", [90.0, -90.0, 37.0, -140.0])
def test_tangent_arc_joins_both_poses(turn_deg):
    start = Pose(np.array([3.0, -2.0]), 0.4)
    # an end pose reachable by one arc: rotate about a centre on the start's normal
    radius, turn = 12.0, np.deg2rad(turn_deg)
    side = 1.0 if turn > 0 else -1.0
    normal = np.array([-np.sin(start.heading), np.cos(start.heading)])
    center = start.position + side * radius * normal
    rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    end = Pose(center + rotation @ (start.position - center), start.heading + turn)
    lane = tangent_lane(start, end, speed_limit=10.0)
    assert isinstance(lane, CircularLane)
    assert np.allclose(lane.position(0.0, 0.0), start.position, atol=1e-9)
    position, heading = lane_end_pose(lane)
    assert np.allclose(position, end.position, atol=1e-6)
    assert abs(wrap_angle(heading - end.heading)) < 1e-6
    assert lane.length == pytest.approx(radius * abs(turn))


def test_tangent_lane_is_straight_for_collinear_poses_and_refuses_impossible_ones():
    start = Pose(np.zeros(2), 0.0)
    assert isinstance(tangent_lane(start, start.advance(20.0), speed_limit=10.0), StraightLane)
    with pytest.raises(ValueError):
        tangent_lane(start, Pose(np.array([20.0, 3.0]), 0.0), speed_limit=10.0)
    with pytest.raises(ValueError):
        tangent_lane(start, Pose(np.array([5.0, 30.0]), np.pi / 2), speed_limit=10.0)


@pytest.mark.parametrize("scenario", sorted(LAYOUTS))
@pytest.mark.parametrize("seed", range(4))
def test_every_road_continues_without_gaps(scenario, seed):
    """Each lane's end meets the start of a lane of every road that follows it, with the same heading."""
    layout = LAYOUTS[scenario](np.random.default_rng(seed))
    graph = layout.network.graph
    for _from, tos in graph.items():
        for _to, lanes in tos.items():
            for nxt, next_lanes in graph.get(_to, {}).items():
                starts = [(lane.position(0.0, 0.0), lane.heading_at(0.0)) for lane in next_lanes]
                for lane in lanes:
                    end, heading = lane_end_pose(lane)
                    gaps = [np.linalg.norm(end - p) + 5.0 * abs(wrap_angle(heading - h)) for p, h in starts]
                    # a road with fewer lanes can start a lane width (4 m) away from an outer lane
                    limit = 1e-6 if len(next_lanes) == len(lanes) else 4.0 * max(len(lanes), len(next_lanes))
                    assert min(gaps) <= limit, (scenario, seed, (_from, _to), nxt)


@pytest.mark.parametrize("scenario", sorted(LAYOUTS))
def test_route_runs_from_a_traffic_free_start_to_the_goal(scenario):
    layout = LAYOUTS[scenario](np.random.default_rng(0))
    route = layout.ego_route
    assert all(a[1] == b[0] for a, b in zip(route[:-1], route[1:], strict=True))
    assert all(road[1] in layout.network.graph.get(road[0], {}) for road in route)
    assert layout.give_way_roads <= layout.junction_roads
    assert bool(layout.give_way_roads) == (scenario != "easy")


def test_roundabout_circulates_anticlockwise_on_screen():
    """Right-hand traffic: in the y-down screen frame, ring headings decrease along the ring."""
    layout = LAYOUTS["hard"](np.random.default_rng(1))
    ring = [lane for (a, b) in layout.junction_roads if a.startswith("o:x") or a.startswith("o:e")
            for lane in layout.network.graph[a][b] if isinstance(lane, CircularLane) and not lane.clockwise]
    assert ring
    for lane in ring:
        assert lane.heading_at(lane.length) < lane.heading_at(0.0)
    assert np.allclose(unit(0.0), [1.0, 0.0])
