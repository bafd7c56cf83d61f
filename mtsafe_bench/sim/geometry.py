"""Road-building primitives on top of highway-env's lanes.

highway-env has no open curved road, no T-junction and no roundabout with arbitrary arms among its
stock scenes, so the three scenario families are assembled here from its lane classes
(`StraightLane`, `CircularLane`) inside a `RoadNetwork`.

Frame: highway-env's screen frame, where y points down. A positive change of heading is therefore a
right turn, and a lane's positive lateral offset lies to its right; lane 0 of a road is its leftmost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from highway_env.road.lane import AbstractLane, LineType
from highway_env.road.road import RoadNetwork

from mtsafe_bench.sim.portable import PortableCircularLane, PortableStraightLane, dot, solve2, unit

LANE_WIDTH: float = AbstractLane.DEFAULT_WIDTH
TWO_PI = 2.0 * np.pi

NONE, STRIPED, CONTINUOUS = LineType.NONE, LineType.STRIPED, LineType.CONTINUOUS_LINE


def wrap_angle(angle: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return float((angle + np.pi) % TWO_PI - np.pi)


def right_normal(heading: float) -> np.ndarray:
    """Unit vector to the right of a heading (highway-env's positive lateral direction)."""
    return np.array([-math.sin(heading), math.cos(heading)])


def road_line_types(lane: int, lanes: int) -> tuple[int, int]:
    """Solid edges on the outside of a multi-lane carriageway, dashes between its lanes."""
    left = CONTINUOUS if lane == 0 else STRIPED
    right = CONTINUOUS if lane == lanes - 1 else NONE
    return left, right


@dataclass(frozen=True)
class Pose:
    position: np.ndarray
    heading: float

    def advance(self, distance: float, lateral: float = 0.0) -> Pose:
        p = self.position + distance * unit(self.heading) + lateral * right_normal(self.heading)
        return Pose(p, self.heading)


def add_straight_road(
    net: RoadNetwork,
    start_node: str,
    end_node: str,
    start: Pose,
    length: float,
    *,
    lanes: int = 1,
    speed_limit: float,
    priority: int = 0,
    width: float = LANE_WIDTH,
    line_types: tuple[int, int] | None = None,
) -> Pose:
    """Add a straight road whose lane 0 starts at `start`; return the end pose of lane 0."""
    for lane in range(lanes):
        a = start.advance(0.0, lane * width).position
        b = start.advance(length, lane * width).position
        net.add_lane(
            start_node,
            end_node,
            PortableStraightLane(
                a, b, width=width, speed_limit=speed_limit, priority=priority,
                line_types=line_types or road_line_types(lane, lanes),
            ),
        )
    return start.advance(length)


def add_arc_road(
    net: RoadNetwork,
    start_node: str,
    end_node: str,
    start: Pose,
    radius: float,
    angle: float,
    *,
    lanes: int = 1,
    speed_limit: float,
    priority: int = 0,
    width: float = LANE_WIDTH,
) -> Pose:
    """Add a concentric multi-lane curve; `radius` is lane 0's, `angle` > 0 turns right."""
    turn_right = angle > 0
    side = 1.0 if turn_right else -1.0
    center = start.position + side * radius * right_normal(start.heading)
    phase0 = math.atan2(*(start.position - center)[::-1])
    phase1 = phase0 + angle
    for lane in range(lanes):
        lane_radius = radius - side * lane * width
        if lane_radius <= width:
            raise ValueError(f"curve radius {radius:.1f} m too tight for {lanes} lanes")
        net.add_lane(
            start_node,
            end_node,
            PortableCircularLane(
                center, lane_radius, phase0, phase1, clockwise=turn_right, width=width,
                speed_limit=speed_limit, priority=priority, line_types=road_line_types(lane, lanes),
            ),
        )
    end_position = center + radius * unit(phase1)
    return Pose(end_position, wrap_angle(start.heading + angle))


def tangent_lane(
    start: Pose,
    end: Pose,
    *,
    speed_limit: float,
    priority: int = 0,
    line_types: tuple[int, int] = (NONE, NONE),
    width: float = LANE_WIDTH,
) -> AbstractLane:
    """The single straight segment or circular arc tangent to both poses.

    Junction connectors and roundabout entries are built this way, so every lane joins its
    neighbours without a kink.
    """
    turn = wrap_angle(end.heading - start.heading)
    if abs(turn) < 1e-6:
        offset = end.position - start.position
        if abs(dot(offset, right_normal(start.heading))) > 1e-6:
            raise ValueError("parallel poses that are not collinear cannot be joined by one lane")
        return PortableStraightLane(
            start.position, end.position, width=width, speed_limit=speed_limit,
            priority=priority, line_types=line_types,
        )
    n0, n1 = right_normal(start.heading), right_normal(end.heading)
    # start + t0 * n0 == end + t1 * n1
    t0, t1 = solve2(np.column_stack([n0, -n1]), end.position - start.position)
    if abs(abs(t0) - abs(t1)) > 1e-6 * max(1.0, abs(t0)):
        raise ValueError("the two poses are not joined by a single tangent arc")
    center = start.position + t0 * n0
    radius = float(abs(t0))
    clockwise = turn > 0
    phase0 = math.atan2(*(start.position - center)[::-1])
    phase1 = math.atan2(*(end.position - center)[::-1])
    sweep = (phase1 - phase0) % TWO_PI if clockwise else -((phase0 - phase1) % TWO_PI)
    return PortableCircularLane(
        center, radius, phase0, phase0 + sweep, clockwise=clockwise, width=width,
        speed_limit=speed_limit, priority=priority, line_types=line_types,
    )


# Arm directions (outward headings) of junctions and roundabouts, in the screen frame.
ARM_HEADINGS = {"E": 0.0, "S": np.pi / 2, "W": np.pi, "N": -np.pi / 2}


@dataclass(frozen=True)
class Arm:
    """One arm of a junction: its direction, length, and the nodes where traffic enters it from
    outside and leaves it to the outside (two nodes, so the road graph has no U-turn edges)."""

    name: str  # one of E, S, W, N
    length: float
    entry: str
    exit: str
    major: bool = False  # arms of the through road have the right of way


def add_junction(
    net: RoadNetwork,
    name: str,
    center: np.ndarray,
    arms: list[Arm],
    *,
    turn_radius: float,
    speed_limit: float,
    connector_speed_limit: float,
) -> tuple[set[tuple[str, str]], set[tuple[str, str]]]:
    """Add a priority junction (cross or T) with one lane each way on every arm.

    Each arm gets an incoming road `entry -> {name}:in{arm}` and an outgoing road
    `{name}:out{arm} -> exit`; every incoming arm joins every other arm (no U-turns). Right of way
    follows highway-env's regulated roads: straight on and right turns from a major arm rank 3, left
    turns from it 2, and the minor arms 1 and 0. Returns all connectors (the junction's interior) and
    the give-way ones among them (rank below 3).
    """
    inner = turn_radius + LANE_WIDTH / 2  # distance from the centre to the stop line
    w2 = LANE_WIDTH / 2
    give_way: set[tuple[str, str]] = set()
    connectors: set[tuple[str, str]] = set()
    for arm in arms:
        theta = ARM_HEADINGS[arm.name]
        out_dir = unit(theta)
        # incoming lane, travelling towards the centre
        in_end = Pose(center + inner * out_dir + w2 * right_normal(theta + np.pi), theta + np.pi)
        in_start = in_end.advance(-arm.length)
        add_straight_road(
            net, arm.entry, f"{name}:in{arm.name}", in_start, arm.length,
            speed_limit=speed_limit, priority=3 if arm.major else 1, line_types=(STRIPED, CONTINUOUS),
        )
        out_start = Pose(center + inner * out_dir + w2 * right_normal(theta), theta)
        add_straight_road(
            net, f"{name}:out{arm.name}", arm.exit, out_start, arm.length,
            speed_limit=speed_limit, priority=3 if arm.major else 1, line_types=(NONE, CONTINUOUS),
        )
    for arm in arms:
        theta_in = ARM_HEADINGS[arm.name] + np.pi
        start = Pose(center + inner * unit(ARM_HEADINGS[arm.name]) + w2 * right_normal(theta_in), theta_in)
        for other in arms:
            if other is arm:
                continue
            theta_out = ARM_HEADINGS[other.name]
            end = Pose(center + inner * unit(theta_out) + w2 * right_normal(theta_out), theta_out)
            turn = wrap_angle(theta_out - theta_in)
            left_turn = turn < -1e-6
            rank = (3 if arm.major else 1) - (1 if left_turn else 0)
            lines = (NONE, NONE) if left_turn else ((NONE, CONTINUOUS) if turn > 1e-6 else (STRIPED, NONE))
            road = (f"{name}:in{arm.name}", f"{name}:out{other.name}")
            net.add_lane(
                *road, tangent_lane(start, end, speed_limit=connector_speed_limit, priority=rank, line_types=lines)
            )
            connectors.add(road)
            if rank < 3:
                give_way.add(road)
    return connectors, give_way


def add_roundabout(
    net: RoadNetwork,
    name: str,
    center: np.ndarray,
    arms: list[Arm],
    *,
    radius: float,
    entry_radius: float,
    speed_limit: float,
    ring_speed_limit: float,
) -> tuple[float, set[tuple[str, str]], set[tuple[str, str]]]:
    """Add a one-lane roundabout circulating anticlockwise on screen (right-hand traffic).

    Every arm has an approach lane `entry -> {name}:in{arm}`, a right-turning entry arc tangent to the
    ring, a matching exit arc and a departure lane `{name}:out{arm} -> exit`. The ring has priority
    over the entries. Returns the distance from the centre at which the arms start, the interior
    (entry, ring and exit arcs) and the entries (where traffic gives way).
    """
    w2 = LANE_WIDTH / 2
    # the entry arc's centre lies entry_radius to the right of the approach lane and touches the ring
    arm_start = float(np.sqrt((radius + entry_radius) ** 2 - (w2 + entry_radius) ** 2))
    half_gap = math.atan2(w2 + entry_radius, arm_start)
    ring_nodes: list[tuple[float, str]] = []
    entries: set[tuple[str, str]] = set()
    interior: set[tuple[str, str]] = set()
    for arm in arms:
        theta = ARM_HEADINGS[arm.name]
        in_end = Pose(center + arm_start * unit(theta) + w2 * right_normal(theta + np.pi), theta + np.pi)
        add_straight_road(
            net, arm.entry, f"{name}:in{arm.name}", in_end.advance(-arm.length), arm.length,
            speed_limit=speed_limit, line_types=(STRIPED, CONTINUOUS),
        )
        entry_phase = theta - half_gap
        entry_point = Pose(center + radius * unit(entry_phase), entry_phase - np.pi / 2)
        entry = (f"{name}:in{arm.name}", f"{name}:e{arm.name}")
        net.add_lane(
            *entry, tangent_lane(in_end, entry_point, speed_limit=ring_speed_limit, line_types=(NONE, CONTINUOUS))
        )
        entries.add(entry)
        exit_phase = theta + half_gap
        exit_point = Pose(center + radius * unit(exit_phase), exit_phase - np.pi / 2)
        out_start = Pose(center + arm_start * unit(theta) + w2 * right_normal(theta), theta)
        interior.add((f"{name}:x{arm.name}", f"{name}:out{arm.name}"))
        net.add_lane(
            f"{name}:x{arm.name}", f"{name}:out{arm.name}",
            tangent_lane(exit_point, out_start, speed_limit=ring_speed_limit, line_types=(NONE, CONTINUOUS)),
        )
        add_straight_road(
            net, f"{name}:out{arm.name}", arm.exit, out_start, arm.length,
            speed_limit=speed_limit, line_types=(NONE, CONTINUOUS),
        )
        ring_nodes += [(entry_phase % TWO_PI, f"{name}:e{arm.name}"), (exit_phase % TWO_PI, f"{name}:x{arm.name}")]
    # anticlockwise on screen means decreasing phase
    ring_nodes.sort(reverse=True)
    for i, (phase, node) in enumerate(ring_nodes):
        next_phase, next_node = ring_nodes[(i + 1) % len(ring_nodes)]
        sweep = (phase - next_phase) % TWO_PI
        interior.add((node, next_node))
        net.add_lane(
            node, next_node,
            PortableCircularLane(
                center, radius, phase, phase - sweep, clockwise=False, speed_limit=ring_speed_limit,
                priority=1, line_types=(CONTINUOUS, STRIPED),
            ),
        )
    return arm_start, interior | entries, entries
