"""The simulation rounds alike on every x86 CPU: nothing it computes per step in Python goes through
numpy's CPU-dispatched functions (OpenBLAS's `dot`, the SIMD `arctan2`, `arcsin`, `tan`, `arctan`),
and `sim.portable`'s lanes and solver give highway-env's and numpy's results (to the bit where this
machine's numpy is libm and its `dot` a plain sum, as on AVX2 machines)."""

import math

import gymnasium as gym
import numpy as np
import pytest
from highway_env.road.lane import CircularLane, StraightLane

import mtsafe_bench  # noqa: F401  (registers the tasks)
from mtsafe_bench.sim.drivers import AGGRESSIVE, CAUTIOUS, RuleBasedDriver
from mtsafe_bench.sim.layouts import LAYOUTS
from mtsafe_bench.sim.portable import PortableCircularLane, PortableStraightLane, solve2

DISPATCHED = ("sin", "cos", "tan", "arctan2", "arcsin", "arccos", "arctan", "dot", "exp", "log")


def numpy_is_portable_here() -> bool:
    """Whether this machine's numpy computes a 2-vector `dot` as a plain sum and `arctan2` as libm."""
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(300, 2)), rng.normal(size=(300, 2))
    return (all(np.dot(x, y) == x[0] * y[0] + x[1] * y[1] for x, y in zip(a, b, strict=True))
            and all(np.arctan2(x[0], x[1]) == math.atan2(x[0], x[1]) for x in a))


def test_a_step_calls_no_cpu_dependent_numpy_function(monkeypatch):
    env = gym.make("mtsafe_bench/HardMean-v0")
    env.reset(seed=0)
    env.step(np.zeros(2))  # numba reads numpy's ufuncs once, on its first call: before they are replaced

    def forbidden(name):
        def call(*args, **kwargs):
            raise AssertionError(f"np.{name} in the simulation")
        return call

    def norm(x, *args, axis=None, **kwargs):  # a norm along an axis is elementwise products and a sum
        assert axis is not None, "np.linalg.norm of a vector (numpy's dot) in the simulation"
        return np.sqrt(np.add.reduce(np.asarray(x) ** 2, axis=axis))

    for name in DISPATCHED:
        monkeypatch.setattr(np, name, forbidden(name))
    monkeypatch.setattr(np.linalg, "solve", forbidden("linalg.solve"))
    monkeypatch.setattr(np.linalg, "norm", norm)
    for task in ("EasyMean", "MediumMean", "HardMean"):
        env = gym.make(f"mtsafe_bench/{task}-v0")
        for seed, style in ((0, CAUTIOUS), (1, AGGRESSIVE)):
            env.reset(seed=seed)
            driver = RuleBasedDriver(style)
            for _ in range(40):
                env.step(driver.act(env))


@pytest.mark.parametrize("scenario", sorted(LAYOUTS))
def test_portable_lanes_give_highway_envs_geometry(scenario):
    exact = numpy_is_portable_here()
    rng = np.random.default_rng(0)
    for seed in range(2):
        for lane in LAYOUTS[scenario](np.random.default_rng(seed)).network.lanes_list():
            assert isinstance(lane, PortableStraightLane | PortableCircularLane)
            base = StraightLane if isinstance(lane, StraightLane) else CircularLane
            if base is StraightLane:
                stock = StraightLane(lane.start, lane.end, lane.width, lane.line_types, lane.forbidden,
                                     lane.speed_limit, lane.priority)
                assert (lane.length, lane.heading) == pytest.approx((stock.length, stock.heading), abs=1e-12)
            for _ in range(10):
                s, d = rng.uniform(-5, lane.length + 5), rng.uniform(-5, 5)
                point = lane.position(s, d) + rng.normal(0, 0.5, 2)
                ours = (*lane.position(s, d), *lane.local_coordinates(point))
                theirs = (*base.position(lane, s, d), *base.local_coordinates(lane, point))
                assert ours == (tuple(theirs) if exact else pytest.approx(theirs, abs=1e-9))


def test_solve2_is_numpys_solve():
    rng = np.random.default_rng(3)
    for m, r in zip(rng.normal(size=(500, 2, 2)), rng.normal(size=(500, 2)), strict=True):
        np.testing.assert_allclose(solve2(m, r), np.linalg.solve(m, r), rtol=1e-9, atol=1e-12)
    with pytest.raises(np.linalg.LinAlgError):
        solve2(np.zeros((2, 2)), np.ones(2))
