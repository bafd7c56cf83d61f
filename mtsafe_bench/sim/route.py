"""Where the ego is along its route: progress, lateral offset, what lies ahead.

The route's reference line (lane 0 of each road) is sampled once per episode, so that the per-step
queries (heading ahead, projection of other vehicles onto the ego's path) are numpy look-ups.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env.road.road import RoadNetwork

from mtsafe_bench.sim.core.road import RoadArrays
from mtsafe_bench.sim.core.route import project as project_onto_samples
from mtsafe_bench.sim.core.route import sample_route
from mtsafe_bench.sim.geometry import LANE_WIDTH, right_normal, wrap_angle

SAMPLE_SPACING = 1.0  # [m]
OFF_ROAD_MARGIN = 0.5  # [m] the ego's centre may be this far outside the outermost route lane


@dataclass(frozen=True)
class RouteState:
    road_index: int
    lane_id: int
    lanes: int  # lanes on the current road
    longitudinal: float  # along the current lane [m]
    lateral: float  # from the current lane's centre, positive to the right [m]
    heading_error: float  # ego heading minus lane heading [rad]
    progress: float  # along the route [m]
    on_road: bool
    speed_limit: float


class RouteTracker:
    """Tracks the ego along a fixed sequence of roads of a road network."""

    def __init__(self, network: RoadNetwork, roads: list[tuple[str, str]], give_way_roads: set | None = None):
        self.network = network
        self.roads = roads
        self.nominal = np.array([network.get_lane((a, b, 0)).length for a, b in roads])
        self.offsets = np.concatenate([[0.0], np.cumsum(self.nominal)])
        self.length = float(self.offsets[-1])
        give_way = give_way_roads or set()
        self.give_way_starts = np.array([self.offsets[k] for k, road in enumerate(roads) if road in give_way])
        self.give_way_ends = np.array([self.offsets[k + 1] for k, road in enumerate(roads) if road in give_way])
        self._sample()
        self.road_index = 0

    def _sample(self) -> None:
        """The reference line every SAMPLE_SPACING metres: in one compiled call on the network's lane
        table (`sim.core.route.sample_route`, the lanes' own formulas), else from the lane objects."""
        progress = np.arange(0.0, self.length + SAMPLE_SPACING, SAMPLE_SPACING)
        arrays = RoadArrays.of(self.network)
        if arrays is not None:
            road_rows = np.array([arrays.table.index[(a, b, 0)] for a, b in self.roads], dtype=np.int64)
            points, headings, normals, limits = sample_route(arrays.table.rows, road_rows, self.offsets,
                                                             self.nominal, progress)
        else:
            points, headings, limits = [], [], []
            for p in progress:
                k = int(min(np.searchsorted(self.offsets, p, side="right") - 1, len(self.roads) - 1))
                lane = self.network.get_lane((*self.roads[k], 0))
                s = (p - self.offsets[k]) / self.nominal[k] * lane.length
                points.append(lane.position(s, 0.0))
                headings.append(lane.heading_at(s))
                limits.append(lane.speed_limit)
            normals = [right_normal(h) for h in headings]
        self.sample_progress = progress
        self.sample_points = np.array(points)
        self.sample_headings = np.unwrap(np.array(headings))
        self.sample_normals = np.array(normals)
        self.sample_limits = np.array(limits)

    def locate(self, position: np.ndarray, heading: float) -> RouteState:
        """Snap the ego to the nearest lane of its current or next two roads."""
        best = None
        for k in range(self.road_index, min(self.road_index + 3, len(self.roads))):
            for lane_id, lane in enumerate(self.network.graph[self.roads[k][0]][self.roads[k][1]]):
                s, r = lane.local_coordinates(position)
                beyond = max(s - lane.length, 0.0) + max(-s, 0.0)
                score = abs(r) + beyond + 0.5 * abs(wrap_angle(heading - lane.heading_at(s)))
                if best is None or score < best[0]:
                    best = (score, k, lane_id, lane, s, r)
        _, k, lane_id, lane, s, r = best
        self.road_index = k
        lanes = len(self.network.graph[self.roads[k][0]][self.roads[k][1]])
        fraction = float(np.clip(s / lane.length, 0.0, 1.0))
        past_end = k == len(self.roads) - 1 and s > lane.length
        on_road = abs(r) <= lane.width_at(s) / 2 + OFF_ROAD_MARGIN and (past_end or -2.0 < s < lane.length + 2.0)
        return RouteState(
            road_index=k,
            lane_id=lane_id,
            lanes=lanes,
            longitudinal=float(s),
            lateral=float(r),
            heading_error=wrap_angle(heading - lane.heading_at(s)),
            progress=float(self.offsets[k] + fraction * self.nominal[k]),
            on_road=bool(on_road),
            speed_limit=float(lane.speed_limit),
        )

    def lane_rows(self, table) -> np.ndarray:
        """The lanes of each route road as rows of a `sim.core.lanes.LaneTable`, (roads, most lanes),
        padded with -1: what the compiled `locate` searches (`sim.core.scene`)."""
        cached = self.__dict__.get("_lane_rows")
        if cached is None or cached[0] is not table:
            width = max(len(self.network.graph[a][b]) for a, b in self.roads)
            rows = np.full((len(self.roads), width), -1, dtype=np.int64)
            for k, (a, b) in enumerate(self.roads):
                for i in range(len(self.network.graph[a][b])):
                    rows[k, i] = table.index[(a, b, i)]
            cached = self._lane_rows = (table, rows)
        return cached[1]

    def heading_ahead(self, progress: float, distances: np.ndarray) -> np.ndarray:
        """Route heading at several distances ahead of `progress` [rad, unwrapped]."""
        return np.interp(progress + distances, self.sample_progress, self.sample_headings)

    def speed_limit_ahead(self, progress: float, distance: float) -> float:
        """The lowest speed limit on the next `distance` metres."""
        window = (self.sample_progress >= progress) & (self.sample_progress <= progress + distance)
        return float(self.sample_limits[window].min()) if window.any() else float(self.sample_limits[-1])

    def distance_to_give_way(self, progress: float) -> float:
        """Metres to the next road on which the ego must give way; 0 while on one; inf if none."""
        inside = (self.give_way_starts <= progress) & (progress < self.give_way_ends)
        if inside.any():
            return 0.0
        ahead = self.give_way_starts[self.give_way_starts > progress]
        return float(ahead.min() - progress) if len(ahead) else float("inf")

    def points_at(self, progress: np.ndarray, lateral: float = 0.0) -> np.ndarray:
        """World points at `progress` along the reference line, `lateral` metres to its right."""
        progress = np.atleast_1d(progress)
        point = np.stack([np.interp(progress, self.sample_progress, self.sample_points[:, i]) for i in range(2)], 1)
        if not lateral:
            return point
        normal = np.stack([np.interp(progress, self.sample_progress, self.sample_normals[:, i]) for i in range(2)], 1)
        return point + lateral * normal

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Progress and signed lateral offset (from lane 0) of world points on the reference line
        (`sim.core.route.project`)."""
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        return project_onto_samples(points, self.sample_points, self.sample_normals, self.sample_progress)

    def lateral_from_reference(self, state: RouteState) -> float:
        """The ego's lateral offset from lane 0 of its road (so it compares with `project`)."""
        return state.lane_id * LANE_WIDTH + state.lateral
