"""The compiled scene (`sim.core.scene`) against the numpy reference (`sim.scene.reference_scene`):
the same bits, so the compiled scene changes no dataset; and the env's choice between them."""

from dataclasses import asdict
from fractions import Fraction

import gymnasium as gym
import numpy as np
import pytest
from numba import njit

import mtsafe_bench  # noqa: F401  (registers the tasks)
from mtsafe_bench.sim.core.scene import dot2, fma
from mtsafe_bench.sim.drivers import AGGRESSIVE, CAUTIOUS, RuleBasedDriver
from mtsafe_bench.sim.scene import compiled_scene, reference_observation, reference_scene

LANE_FIELDS = ("exists", "leader_gap", "leader_closing", "follower_gap", "follower_closing", "path_clearance",
               "headway_gap", "crossing_gap", "crossing_clearance", "conflict_time")


def numpy_dot_is_an_fma_chain() -> bool:
    """Whether this machine's BLAS sums a 2-vector dot product as the kernel emulates it (OpenBLAS
    with FMA does; another BLAS or a CPU without FMA may not, and then only rounding agrees)."""
    rng = np.random.default_rng(1)
    pairs = rng.normal(size=(500, 2, 2))
    return all(np.dot(a, b) == _dot2(a[0], a[1], b[0], b[1]) for a, b in pairs)


def same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@njit
def _fma(a, b, c):
    return fma(a, b, c)


@njit
def _dot2(a0, a1, b0, b1):
    return dot2(a0, a1, b0, b1)


def test_fma_rounds_once():
    rng = np.random.default_rng(0)
    for a, b, c in rng.normal(size=(2000, 3)) * [1e3, 1.0, 1e3]:
        assert _fma(a, b, c) == float(Fraction(a) * Fraction(b) + Fraction(c))


@pytest.mark.parametrize("task", ["EasyDense", "MediumMean", "HardSparse", "HardDense"])
def test_the_compiled_scene_gives_the_reference_bits(task):
    """Every number of the scene and every bit of the observation, in cautious and aggressive
    episodes (junction waits, crossing cars, give-way conflicts, curves and roundabouts)."""
    exact = numpy_dot_is_an_fma_chain()  # elsewhere the two agree to rounding, and the episodes part

    def agree(a, b) -> bool:
        if exact:
            return same_bits(a, b)
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        return a.shape == b.shape and np.allclose(a, b, rtol=0.0, atol=1e-6, equal_nan=True)
    env = gym.make(f"mtsafe_bench/{task}-v0").unwrapped
    checked = ghosts = conflicts = 0
    for seed, params in ((0, CAUTIOUS), (1, AGGRESSIVE)):
        env.reset(seed=seed)
        driver = RuleBasedDriver(params)
        for _ in range(150):
            arrays = env.road.compiled_vehicles()
            assert arrays is not None
            road_index = env.tracker.road_index
            reference = reference_scene(env)
            expected = reference_observation(env, reference)
            env.tracker.road_index = road_index
            scene = compiled_scene(env, arrays)
            assert agree(list(asdict(scene.state).values()), list(asdict(reference.state).values()))
            assert env.tracker.road_index == reference.state.road_index
            for field in LANE_FIELDS:
                assert agree(getattr(scene.lanes, field), getattr(reference.lanes, field)), field
            assert len(scene.lanes.ghosts) == len(reference.lanes.ghosts)
            for ghost, other in zip(scene.lanes.ghosts, reference.lanes.ghosts, strict=True):
                assert agree(ghost.position, other.position)
                assert agree([ghost.heading, ghost.LENGTH, ghost.WIDTH], [other.heading, other.LENGTH, other.WIDTH])
            assert agree(scene.headway, reference.headway)
            for field in ("positions", "velocities", "headings", "lengths", "widths"):
                assert agree(getattr(scene.others, field), getattr(reference.others, field)), field
            assert agree(scene.observation, expected)
            checked += 1
            ghosts += len(scene.lanes.ghosts) > 0
            conflicts += bool(np.isfinite(scene.lanes.conflict_time))
            _, _, terminated, truncated, _ = env.step(driver.act(env))
            if terminated or truncated:
                break
    assert checked > 100
    if not task.startswith("Easy"):
        assert ghosts and conflicts  # the crossing-car and give-way paths ran


def test_the_env_computes_the_compiled_scene_and_the_objects_simulation_the_reference():
    compiled = gym.make("mtsafe_bench/MediumMean-v0").unwrapped
    objects = gym.make("mtsafe_bench/MediumMean-v0", config={"compiled": False}).unwrapped
    first, _ = compiled.reset(seed=3)
    second, _ = objects.reset(seed=3)
    assert compiled.current_scene().observation is not None
    assert objects.current_scene().observation is None
    assert same_bits(first, second)
    first[0] = 7.0  # the caller's array is its own: the scene's is not changed
    assert compiled.current_scene().observation[0] != 7.0


def test_the_scene_read_from_the_held_arrays_is_the_scene_read_from_the_objects(monkeypatch):
    """The scene takes the other vehicles and their route rows from the road's held arrays where
    they still equal the objects (`SpatialRoad.current_arrays`): the same bits as gathering them from
    the objects, and the arrays are used on almost every step (a spawn or a tow adds or drops rows), on Hard's
    densest traffic."""
    from mtsafe_bench.sim.traffic import SpatialRoad

    env = gym.make("mtsafe_bench/HardDense-v0").unwrapped
    env.reset(seed=4)
    driver, held = RuleBasedDriver(AGGRESSIVE, seed=4), 0
    for _ in range(100):
        _, _, terminated, truncated, _ = env.step(driver.act(env))
        if terminated or truncated:
            break
        from_arrays = env.scene()
        held += env.road.current_arrays() is not None
        with monkeypatch.context() as patch:
            patch.setattr(SpatialRoad, "current_arrays", lambda road: None)
            from_objects = env.scene()
        assert np.array_equal(from_arrays.observation, from_objects.observation)
        assert np.array_equal(from_arrays.others.positions, from_objects.others.positions)
        assert np.array_equal(from_arrays.others.speeds, from_objects.others.speeds)
    assert held > 90
