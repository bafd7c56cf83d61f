"""Lane geometry and vector math that round alike on every x86 CPU.

numpy's `dot` goes to OpenBLAS, whose kernel depends on the CPU (an fma chain on AVX-512 Xeons, a
plain sum of products on AVX2 machines), and on AVX-512 machines its `arctan2` runs SIMD code that
differs from libm's (in ~7% of random cases on the Xeon), as `arcsin`, `tan` and `arctan` may (the
same SIMD library serves them there). highway-env's lanes and a few of the
simulator's own decisions used them, so the same seed gave different episodes on different CPUs
(the `cpu` Hard datasets of an Intel Xeon and an AMD EPYC differed). Everything the simulation
computes in Python now goes through libm (`math`) and explicit products, as the compiled kernels
do: on an AVX2 machine (numpy's functions there are libm's, its 2-vector `dot` a plain sum) these
give numpy's bits, so no dataset built there changes.
"""

from __future__ import annotations

import math

import numpy as np
from highway_env import utils
from highway_env.road.lane import AbstractLane, CircularLane, LineType, StraightLane


def dot(a, b) -> float:
    """The dot product of two 2-vectors, summed as a0 b0 + a1 b1 (no fused multiply-add)."""
    return float(a[0] * b[0] + a[1] * b[1])


def norm(v) -> float:
    """The length of a 2-vector: sqrt(v0^2 + v1^2), as `np.linalg.norm` of a vector computes it
    through a plain `dot`."""
    return math.sqrt(v[0] * v[0] + v[1] * v[1])


def unit(heading: float) -> np.ndarray:
    """(cos, sin) of a heading, from libm."""
    return np.array([math.cos(heading), math.sin(heading)])


def solve2(m: np.ndarray, r: np.ndarray) -> tuple[float, float]:
    """x with m x = r for a 2 x 2 m: LAPACK's LU with partial pivoting, the pivot's reciprocal
    scaling the column (`np.linalg.solve`'s bits on an AVX2 machine, in plain operations)."""
    a, b, c, d = float(m[0, 0]), float(m[0, 1]), float(m[1, 0]), float(m[1, 1])
    r1, r2 = float(r[0]), float(r[1])
    if abs(c) > abs(a):
        a, b, c, d, r1, r2 = c, d, a, b, r2, r1
    if a == 0.0:
        raise np.linalg.LinAlgError("Singular matrix")
    scale = c * (1.0 / a)
    pivot = d - scale * b
    if pivot == 0.0:
        raise np.linalg.LinAlgError("Singular matrix")
    x2 = (r2 - scale * r1) / pivot
    return (r1 - b * x2) / a, x2


class PortableStraightLane(StraightLane):
    """highway-env's straight lane with its heading, length and projection from libm and plain
    products."""

    def __init__(self, start, end, width: float = AbstractLane.DEFAULT_WIDTH, line_types=None,
                 forbidden: bool = False, speed_limit: float = 20, priority: int = 0) -> None:
        self.start, self.end = np.array(start), np.array(end)
        delta = self.end - self.start
        self.width, self.line_types = width, line_types or [LineType.STRIPED, LineType.STRIPED]
        self.heading = math.atan2(delta[1], delta[0])
        self.length = norm(delta)
        self.direction = delta / self.length
        self.direction_lateral = np.array([-self.direction[1], self.direction[0]])
        self.forbidden, self.priority, self.speed_limit = forbidden, priority, speed_limit

    def local_coordinates(self, position: np.ndarray) -> tuple[float, float]:
        delta = position - self.start
        return dot(delta, self.direction), dot(delta, self.direction_lateral)


class PortableCircularLane(CircularLane):
    """highway-env's circular lane with its position and projection from libm and plain products."""

    def position(self, longitudinal: float, lateral: float) -> np.ndarray:
        phi = self.direction * longitudinal / self.radius + self.start_phase
        return self.center + (self.radius - lateral * self.direction) * unit(phi)

    def local_coordinates(self, position: np.ndarray) -> tuple[float, float]:
        delta = position - self.center
        phi = math.atan2(delta[1], delta[0])
        phi = self.start_phase + utils.wrap_to_pi(phi - self.start_phase)
        r = norm(delta)
        return self.direction * (phi - self.start_phase) * self.radius, self.direction * (self.radius - r)


def sin_cos(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Elementwise sine and cosine from libm."""
    values = np.asarray(angles, dtype=np.float64).ravel().tolist()
    shape = np.shape(angles)
    return (np.array([math.sin(a) for a in values], dtype=np.float64).reshape(shape),
            np.array([math.cos(a) for a in values], dtype=np.float64).reshape(shape))


def front_distance(vehicle, other) -> float:
    """highway-env's `front_distance_to`: the other's offset along the vehicle's heading."""
    return dot(unit(vehicle.heading), other.position - vehicle.position)
