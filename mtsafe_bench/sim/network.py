"""highway-env's `RoadNetwork` whose closest-lane lookup measures every lane in one compiled call.

highway-env looks a new vehicle's lane up by calling every lane's `distance_with_heading` in
Python (`Vehicle.__init__`), a few hundred microseconds on the junction layouts: most of the cost of
spawning a car. The compiled distances agree with the lanes' own to rounding, not to the bit, so a
near tie (lanes that start at the same point, say) is settled by highway-env's own distances of the
tied lanes: the result is always highway-env's.
"""

from __future__ import annotations

import numpy as np
from highway_env.road.road import LaneIndex, RoadNetwork

from mtsafe_bench.sim.core.lanes import distances_with_heading
from mtsafe_bench.sim.core.road import RoadArrays

TIE_TOLERANCE = 1e-9  # [m]: far above the compiled distances' rounding (~1e-15 m), far below any real gap


class LookupNetwork(RoadNetwork):
    """A road network built like any other; only `get_closest_lane_index` is faster. The lane table
    is read on the first lookup, so build the network whole before placing vehicles on it."""

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None) -> LaneIndex:
        arrays = RoadArrays.of(self)
        if heading is None or arrays is None:
            return super().get_closest_lane_index(position, heading)
        distances = distances_with_heading(arrays.table.rows, float(position[0]), float(position[1]), float(heading))
        near = np.flatnonzero(distances <= distances.min() + TIE_TOLERANCE)
        if len(near) == 1:
            return arrays.table.keys[int(near[0])]
        return tied_lane(arrays, near, position, heading)


def tied_lane(arrays: RoadArrays, near: np.ndarray, position: np.ndarray, heading: float) -> LaneIndex:
    """Of lane rows `near` (ascending) that tie within TIE_TOLERANCE, the first nearest by
    highway-env's own distances: the lane highway-env's search over every lane picks."""
    exact = [arrays.lanes[int(k)].distance_with_heading(position, heading) for k in near]
    return arrays.table.keys[int(near[int(np.argmin(exact))])]
