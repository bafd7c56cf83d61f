"""Seeded road layouts of the three scenario families.

Each generator draws its geometry (lengths, curvature, lane count, speed limit, spawn arm, route
choice) from the episode's random generator, so that a policy cannot memorise one map, and returns a
`Layout`: the highway-env road network plus everything the environment needs to place the ego,
route it and feed traffic.

Block sequences follow the MetaDrive tasks that the paper used: Easy "SCS" (straight, curve,
straight), Medium "XST" (cross intersection, straight, T-junction), Hard "TRO" (T-junction,
roundabout, on-ramp).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from highway_env.road.road import RoadNetwork

from mtsafe_bench.sim.geometry import (
    LANE_WIDTH,
    Arm,
    Pose,
    add_arc_road,
    add_junction,
    add_roundabout,
    add_straight_road,
    tangent_lane,
)
from mtsafe_bench.sim.network import LookupNetwork

Road = tuple[str, str]


def outer_arm(name: str, node: str, length: float, major: bool = False) -> Arm:
    """An arm at the edge of the map: traffic enters at `node+` and leaves at `node-`."""
    return Arm(name, length, entry=f"{node}+", exit=f"{node}-", major=major)


@dataclass
class Layout:
    """A road network with the ego's route and the traffic's sources and sinks."""

    network: RoadNetwork
    ego_route: list[Road]
    traffic_sources: list[Road]
    traffic_sinks: list[str]
    give_way_roads: set[Road] = field(default_factory=set)
    junction_roads: set[Road] = field(default_factory=set)  # interiors of junctions and roundabouts
    obstacles: list[np.ndarray] = field(default_factory=list)
    params: dict[str, float | int | str] = field(default_factory=dict)

    @property
    def total_lane_length(self) -> float:
        return float(sum(lane.length for lane in self.network.lanes_list()))


def route_roads(network: RoadNetwork, first: Road, goal: str) -> list[Road]:
    """The roads from `first` to the node `goal`, by breadth-first search."""
    path = network.shortest_path(first[1], goal)
    if not path:
        raise ValueError(f"no route from {first} to {goal}")
    return [first] + list(zip(path[:-1], path[1:], strict=True))


def easy_layout(rng: np.random.Generator) -> Layout:
    """SCS: a one-way multi-lane road, straight, one curve, straight."""
    lanes = int(rng.integers(2, 5))
    limit = float(rng.uniform(16.0, 22.0))
    first, last = float(rng.uniform(80.0, 160.0)), float(rng.uniform(80.0, 160.0))
    angle = float(np.deg2rad(rng.uniform(30.0, 110.0)) * rng.choice([-1.0, 1.0]))
    radius = float(rng.uniform(40.0, 150.0))
    if angle > 0:  # right turn: lane 0 is the outer lane, keep the inner one drivable
        radius += (lanes - 1) * LANE_WIDTH
    net = LookupNetwork()
    pose = Pose(np.zeros(2), 0.0)
    pose = add_straight_road(net, "s1", "c1", pose, first, lanes=lanes, speed_limit=limit)
    pose = add_arc_road(net, "c1", "s2", pose, radius, angle, lanes=lanes, speed_limit=limit)
    add_straight_road(net, "s2", "end", pose, last, lanes=lanes, speed_limit=limit)
    return Layout(
        network=net,
        ego_route=[("s1", "c1"), ("c1", "s2"), ("s2", "end")],
        traffic_sources=[("s1", "c1")],
        traffic_sinks=["end"],
        params={"lanes": lanes, "speed_limit": limit, "curve_radius": radius, "curve_angle_deg": np.rad2deg(angle)},
    )


def medium_layout(rng: np.random.Generator) -> Layout:
    """XST: a cross intersection, a straight link, a T-junction, one lane each way."""
    limit = float(rng.uniform(10.0, 14.0))
    turn_radius = float(rng.uniform(8.0, 12.0))
    inner = turn_radius + LANE_WIDTH / 2
    arm = lambda: float(rng.uniform(50.0, 90.0))  # noqa: E731
    link = float(rng.uniform(70.0, 130.0))
    net = LookupNetwork()
    kw = dict(turn_radius=turn_radius, speed_limit=limit, connector_speed_limit=0.6 * limit)
    interior, give_way = add_junction(
        net, "x", np.zeros(2),
        [outer_arm("S", "x:s", arm()), outer_arm("W", "x:w", arm(), major=True), outer_arm("N", "x:n", arm()),
         Arm("E", link / 2, entry="mid:w", exit="mid:e", major=True)],
        **kw,
    )
    t_center = np.array([2 * inner + link, 0.0])
    t_interior, t_give_way = add_junction(
        net, "t", t_center,
        [Arm("W", link / 2, entry="mid:e", exit="mid:w"), outer_arm("N", "t:n", arm(), major=True),
         outer_arm("S", "t:s", arm(), major=True)],
        **kw,
    )
    start_arm = str(rng.choice(["S", "W", "N"]))
    goal = str(rng.choice(["t:n-", "t:s-"]))
    first = (f"x:{start_arm.lower()}+", f"x:in{start_arm}")
    return Layout(
        network=net,
        ego_route=route_roads(net, first, goal),
        traffic_sources=[("x:s+", "x:inS"), ("x:w+", "x:inW"), ("x:n+", "x:inN"), ("t:n+", "t:inN"),
                         ("t:s+", "t:inS")],
        traffic_sinks=["x:s-", "x:w-", "x:n-", "t:n-", "t:s-"],
        give_way_roads=give_way | t_give_way,
        junction_roads=interior | t_interior,
        params={"speed_limit": limit, "turn_radius": turn_radius, "link": link, "start_arm": start_arm, "goal": goal},
    )


def hard_layout(rng: np.random.Generator) -> Layout:
    """TRO: a T-junction, a roundabout, then a road with an on-ramp merging from the right."""
    limit = float(rng.uniform(10.0, 14.0))
    turn_radius = float(rng.uniform(8.0, 12.0))
    ring_radius = float(rng.uniform(18.0, 30.0))
    entry_radius = float(rng.uniform(10.0, 15.0))
    arm = lambda: float(rng.uniform(45.0, 80.0))  # noqa: E731
    net = LookupNetwork()
    t_east, ring_west = float(rng.uniform(25.0, 45.0)), float(rng.uniform(25.0, 45.0))
    interior, give_way = add_junction(
        net, "t", np.zeros(2),
        [outer_arm("W", "t:w", arm(), major=True), outer_arm("S", "t:s", arm()),
         Arm("E", t_east, entry="link:w", exit="link:e", major=True)],
        turn_radius=turn_radius, speed_limit=limit, connector_speed_limit=0.6 * limit,
    )
    inner = turn_radius + LANE_WIDTH / 2
    pre_merge = float(rng.uniform(40.0, 70.0))
    arm_start = float(np.sqrt((ring_radius + entry_radius) ** 2 - (LANE_WIDTH / 2 + entry_radius) ** 2))
    ring_center = np.array([inner + t_east + ring_west + arm_start, 0.0])
    _, ring_interior, entries = add_roundabout(
        net, "o", ring_center,
        [Arm("W", ring_west, entry="link:e", exit="link:w"), outer_arm("N", "o:n", arm()),
         outer_arm("S", "o:s", arm()), Arm("E", pre_merge, entry="h:wb", exit="h:b")],
        radius=ring_radius, entry_radius=entry_radius, speed_limit=limit, ring_speed_limit=0.7 * limit,
    )
    merge, post = float(rng.uniform(60.0, 100.0)), float(rng.uniform(60.0, 100.0))
    merge_start = Pose(ring_center + np.array([arm_start + pre_merge, LANE_WIDTH / 2]), 0.0)
    add_straight_road(net, "h:b", "h:c", merge_start, merge, lanes=2, speed_limit=limit)
    add_straight_road(net, "h:c", "h:d", merge_start.advance(merge), post, speed_limit=limit)
    westbound = Pose(merge_start.position + np.array([merge + post, -LANE_WIDTH]), np.pi)
    add_straight_road(net, "h:w+", "h:wb", westbound, merge + post, speed_limit=limit)
    # the ramp: a straight climbing at ramp_angle, then a right-hand arc into lane 1 of the merge road
    ramp_angle = float(np.deg2rad(rng.uniform(10.0, 20.0)))
    ramp_radius = float(rng.uniform(60.0, 100.0))
    ramp_end = merge_start.advance(0.0, LANE_WIDTH)
    arc_center = ramp_end.position + ramp_radius * np.array([0.0, 1.0])
    arc_start = Pose(arc_center - ramp_radius * np.array([math.sin(ramp_angle), math.cos(ramp_angle)]), -ramp_angle)
    ramp_length = float(rng.uniform(50.0, 80.0))
    add_straight_road(net, "r:a", "r:b", arc_start.advance(-ramp_length), ramp_length, speed_limit=limit)
    net.add_lane("r:b", "h:b", tangent_lane(arc_start, ramp_end, speed_limit=limit))
    start_arm = str(rng.choice(["W", "S"]))
    first = (f"t:{start_arm.lower()}+", f"t:in{start_arm}")
    return Layout(
        network=net,
        ego_route=route_roads(net, first, "h:d"),
        traffic_sources=[("t:w+", "t:inW"), ("t:s+", "t:inS"), ("o:n+", "o:inN"), ("o:s+", "o:inS"),
                         ("r:a", "r:b"), ("h:w+", "h:wb")],
        traffic_sinks=["t:w-", "t:s-", "o:n-", "o:s-", "h:d"],
        give_way_roads=give_way | entries,
        junction_roads=interior | ring_interior,
        obstacles=[merge_start.advance(merge, LANE_WIDTH).position],
        params={"speed_limit": limit, "ring_radius": ring_radius, "start_arm": start_arm, "merge_length": merge},
    )


LAYOUTS: dict[str, Callable[[np.random.Generator], Layout]] = {
    "easy": easy_layout,
    "medium": medium_layout,
    "hard": hard_layout,
}
