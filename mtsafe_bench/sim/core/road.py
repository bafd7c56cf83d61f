"""What the compiled kernels know of a road network, built once per network: the lane table, the
neighbour-search lanes, the lane-lookup candidates, each lane's road and side lanes (for the lane
changes), and the lane objects by row (for the objects that the highway-env side of the simulator
still holds)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from highway_env.road.lane import AbstractLane
from highway_env.road.road import RoadNetwork

from mtsafe_bench.sim.core.lanes import LaneTable
from mtsafe_bench.sim.core.mobil import lane_structure
from mtsafe_bench.sim.core.search import SearchLanes
from mtsafe_bench.sim.core.substep import lane_candidates


@dataclass(frozen=True)
class RoadArrays:
    table: LaneTable
    search: SearchLanes
    candidate_start: np.ndarray
    candidates: np.ndarray
    road: np.ndarray  # (n,) int64: the road each lane row belongs to
    lane_id: np.ndarray  # (n,) int64: its index within the road
    side: np.ndarray  # (n, 2) int64: the rows of its left and right neighbour lanes, -1: none
    lanes: tuple[AbstractLane, ...]  # by row

    @cached_property
    def road_numbers(self) -> dict[tuple[str, str], int]:
        """Each road's number (`road`'s values), by its (from, to) nodes."""
        return {key[:2]: int(self.road[row]) for row, key in enumerate(self.table.keys)}

    @cached_property
    def road_rows(self) -> np.ndarray:
        """(roads, most lanes) int64: the row of each road's lane i, -1 past its last lane."""
        rows = np.full((int(self.road.max()) + 1, int(self.lane_id.max()) + 1), -1, dtype=np.int64)
        rows[self.road, self.lane_id] = np.arange(len(self.road))
        return rows

    @cached_property
    def road_lanes(self) -> np.ndarray:
        """(roads,) int64: how many lanes each road has."""
        return (self.road_rows >= 0).sum(axis=1).astype(np.int64)

    @cached_property
    def beside(self) -> np.ndarray:
        """Per lane row, whether it has a lane beside it (a lane change to consider)."""
        return (self.side >= 0).any(axis=1)

    @classmethod
    def of(cls, network: RoadNetwork) -> RoadArrays | None:
        """The network's arrays, cached on it; None when it has a lane the kernels do not know."""
        cache = network.__dict__
        if "_mtsafe_arrays" not in cache:
            try:
                table = LaneTable.from_network(network)
            except TypeError:
                cache["_mtsafe_arrays"] = None
            else:
                start, rows = lane_candidates(network, table)
                cache["_mtsafe_arrays"] = cls(table, SearchLanes.from_network(network, table), start, rows,
                                              *lane_structure(network, table),
                                              tuple(network.get_lane(key) for key in table.keys))
        return cache["_mtsafe_arrays"]
