"""What went wrong when an episode fails: a label for the ego's collision or leaving the road.

A failure rate says how often; the label says what to fix (docs/imitation.md: behaviour cloning's
failures on the version-5 observation were rear-end collisions at closing speeds of 4-10 m/s, in
states its data did not cover, with a leader its observation did not name). The environment labels
its last step (`info["failure"]`, "" while none) and the evaluation records carry it.
"""

from __future__ import annotations

import math

import numpy as np
from highway_env.vehicle.objects import Obstacle

from mtsafe_bench.sim.geometry import wrap_angle
from mtsafe_bench.sim.portable import norm

FAILURES = (
    "rear_end",  # the ego drove into the vehicle ahead in its path
    "struck_from_behind",  # a vehicle behind in the same path drove into the ego
    "cut_in",  # a vehicle changing lanes moved into the ego
    "lane_change",  # the ego touched a vehicle while it was itself off its lane's centre line
    "side_contact",  # side by side, neither changing lanes
    "junction_conflict",  # a crossing or merging vehicle at an angle of more than 30 degrees
    "obstacle",  # a standing obstacle
    "off_road_curve",  # left the road where the route turns
    "off_road_junction",  # left the road on a junction connector (a wrong or cut turn)
    "off_road_straight",
)
ANGLED = np.radians(30.0)
CURVE = 0.3  # [rad] heading change of the route within +-15 m that makes a place a curve
SAME_PATH = 1.6  # [m] lateral offset below which two cars are in one path
OFF_CENTRE = 0.8  # [m] from its lane's centre (or 0.1 rad of heading error) the ego is changing lanes


def classify_failure(env) -> str:
    """The failure label of a `SafeDrivingEnv` whose ego has just crashed or left the road, else ""."""
    ego, tracker = env.vehicle, env.tracker
    state = tracker.locate(ego.position, ego.heading)
    if ego.crashed:
        return _collision(env, state)
    if state.on_road:
        return ""
    road = tracker.roads[state.road_index]
    if road in env.layout.junction_roads or road in env.layout.give_way_roads:
        return "off_road_junction"
    headings = np.interp([state.progress - 15.0, state.progress + 15.0], tracker.sample_progress,
                         tracker.sample_headings)
    return "off_road_curve" if abs(headings[1] - headings[0]) > CURVE else "off_road_straight"


def _collision(env, state) -> str:
    ego = env.vehicle
    others = [v for v in env.road.vehicles + env.road.objects if v is not ego]
    if not others:
        return "side_contact"
    crashed = [v for v in others if getattr(v, "crashed", False)] or others
    partner = min(crashed, key=lambda v: norm(v.position - ego.position))
    if isinstance(partner, Obstacle):
        return "obstacle"
    if abs(wrap_angle(partner.heading - ego.heading)) > ANGLED:
        return "junction_conflict"
    c, s = math.cos(ego.heading), math.sin(ego.heading)
    offset = partner.position - ego.position
    ahead, across = offset[0] * c + offset[1] * s, -offset[0] * s + offset[1] * c
    if abs(across) < SAME_PATH:
        return "rear_end" if ahead > 0 else "struck_from_behind"
    if getattr(partner, "target_lane_index", None) not in (None, partner.lane_index):
        return "cut_in"
    if abs(state.lateral) > OFF_CENTRE or abs(state.heading_error) > 0.1:
        return "lane_change"
    return "side_contact"
