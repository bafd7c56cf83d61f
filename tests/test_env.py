import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mtsafe_bench  # noqa: F401  (registers the tasks)
from mtsafe_bench.sim.costs import COST_COMPONENTS
from mtsafe_bench.sim.env import SafeDrivingEnv
from mtsafe_bench.sim.observation import feature_names
from mtsafe_bench.sim.tasks import TASKS
from mtsafe_bench.sim.traffic import TrafficVehicle

TASK_NAMES = list(TASKS)
OBS_SIZE = len(feature_names(8))


def rollout(env, seed: int, steps: int = 25, action=(0.3, 0.05)):
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(np.array(action, dtype=np.float32))
        trace += [obs, np.array([reward, info["cost"]])]
        if terminated or truncated:
            break
    return trace


def same(a, b) -> bool:
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("name", TASK_NAMES)
def test_gymnasium_env_checker_passes(name):
    env = gym.make(f"mtsafe_bench/{name}-v0", render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error", category=UserWarning)  # any checker complaint fails the test
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("name", TASK_NAMES)
def test_spaces_are_shared_by_all_tasks(name):
    env = gym.make(f"mtsafe_bench/{name}-v0")
    assert env.observation_space == gym.spaces.Box(-1.0, 1.0, (OBS_SIZE,), np.float32)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    obs, info = env.reset(seed=3)
    assert obs.shape == (OBS_SIZE,) and obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert info["cost"] == 0.0 and set(info["cost_components"]) == set(COST_COMPONENTS)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs)
    assert np.isfinite(reward) and info["cost"] == pytest.approx(sum(info["cost_components"].values()))


def test_same_seed_same_trajectory_across_resets_and_instances():
    a = gym.make("mtsafe_bench/MediumMean-v0")
    b = gym.make("mtsafe_bench/MediumMean-v0")
    first = rollout(a, seed=11)
    assert same(first, rollout(a, seed=11))
    assert same(first, rollout(b, seed=11))
    assert not same(first, rollout(a, seed=12))


def test_geometry_and_traffic_vary_with_the_seed():
    env = gym.make("mtsafe_bench/EasySparse-v0")
    layouts = set()
    for seed in range(6):
        env.reset(seed=seed)
        p = env.unwrapped.layout.params
        layouts.add((p["lanes"], round(p["curve_radius"], 3), round(p["curve_angle_deg"], 3)))
    assert len(layouts) == 6


def test_tasks_in_one_process_do_not_influence_each_other():
    """highway-env's intersection env writes IDMVehicle class attributes; our traffic must not care."""
    env = gym.make("mtsafe_bench/HardMean-v0")
    reference = rollout(env, seed=5)
    hard_params = [v.DISTANCE_WANTED for v in env.unwrapped.road.vehicles if isinstance(v, TrafficVehicle)]
    stock = gym.make("intersection-v0")
    stock.reset(seed=0)  # sets IDMVehicle.DISTANCE_WANTED = 7, COMFORT_ACC_MAX = 6, COMFORT_ACC_MIN = -3
    other = gym.make("mtsafe_bench/EasyDense-v0")
    rollout(other, seed=1)
    assert same(reference, rollout(gym.make("mtsafe_bench/HardMean-v0"), seed=5))
    assert same(reference, rollout(env, seed=5))
    assert hard_params and all(d == hard_params[0] for d in hard_params)
    assert hard_params[0] != 7


def test_traffic_density_scales_vehicle_count():
    counts = {}
    for level in ("Sparse", "Mean", "Dense"):
        env = gym.make(f"mtsafe_bench/Hard{level}-v0")
        env.reset(seed=0)
        counts[level] = len(env.unwrapped.road.vehicles) - 1
    assert counts["Sparse"] < counts["Mean"] < counts["Dense"]


def test_wrong_action_shape_and_nan_raise_clear_errors():
    env = gym.make("mtsafe_bench/EasySparse-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        env.step(0.5)
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="numeric"):
        env.step(["fast", "left"])


def test_out_of_range_action_is_clipped():
    a, b = gym.make("mtsafe_bench/EasySparse-v0"), gym.make("mtsafe_bench/EasySparse-v0")
    assert same(rollout(a, 2, action=(5.0, -3.0)), rollout(b, 2, action=(1.0, -1.0)))


def test_unknown_task_at_construction():
    with pytest.raises(KeyError, match="valid tasks"):
        SafeDrivingEnv(task="UrbanChaos")


def test_rgb_array_render_returns_a_frame():
    env = gym.make("mtsafe_bench/HardSparse-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 0  # something was drawn
    env.close()


def test_a_render_after_steps_draws_the_arrays_state(monkeypatch):
    """The renderer reads the vehicles' objects, which are views of the road's arrays
    (`traffic.ArrayView`): its frame is the one drawn after writing every object back."""
    from mtsafe_bench.sim.drivers import RuleBasedDriver
    from mtsafe_bench.sim.traffic import SpatialRoad

    def frame() -> np.ndarray:
        env = gym.make("mtsafe_bench/MediumMean-v0", render_mode="rgb_array")
        env.reset(seed=0)
        driver = RuleBasedDriver()
        for _ in range(15):
            env.step(driver.act(env.unwrapped))
        image = env.render()
        env.close()
        return image

    lazy = frame()
    release = SpatialRoad.release
    monkeypatch.setattr(SpatialRoad, "release", lambda self: release(self) or self.write_back())
    assert np.array_equal(lazy, frame())


def test_the_ego_never_reverses():
    env = gym.make("mtsafe_bench/EasySparse-v0")
    env.reset(seed=0)
    ego = env.unwrapped.vehicle
    start = ego.position.copy()
    for _ in range(30):
        env.step(np.array([-1.0, 0.0]))
        assert ego.speed >= 0.0
    moved = ego.position - start
    assert np.dot(moved, [np.cos(ego.heading), np.sin(ego.heading)]) >= 0.0


def test_leaving_the_road_terminates_with_its_cost():
    env = gym.make("mtsafe_bench/EasySparse-v0")
    env.reset(seed=0)
    for _ in range(60):
        _, _, terminated, truncated, info = env.step(np.array([0.5, 1.0]))
        if terminated:
            break
    assert terminated and info["off_road"] and not info["arrived"]
    assert info["cost_components"]["off_road"] == env.unwrapped.cost_config.off_road
    assert info["failure"].startswith("off_road_")


def test_collision_terminates_with_its_cost():
    env = gym.make("mtsafe_bench/EasySparse-v0")
    env.reset(seed=0)
    u = env.unwrapped
    ego = u.vehicle
    u.road.vehicles = [ego]  # an empty road but for one stopped car right ahead
    lane = ego.lane
    s = lane.local_coordinates(ego.position)[0]
    blocker = TrafficVehicle(u.road, lane.position(s + 12.0, 0.0), lane.heading_at(s + 12.0), 0.0)
    blocker.target_speed = 0.0
    u.road.vehicles.append(blocker)
    for _ in range(30):
        _, _, terminated, _, info = env.step(np.array([1.0, 0.0]))
        if terminated:
            break
    assert terminated and info["crashed"]
    assert info["cost_components"]["collision"] == u.cost_config.collision
    assert info["failure"] == "rear_end"


def test_a_car_driving_into_the_standing_ego_is_labelled_struck_from_behind():
    env = gym.make("mtsafe_bench/EasySparse-v0")
    env.reset(seed=0)
    u = env.unwrapped
    ego = u.vehicle
    ego.speed = 0.0
    u.road.vehicles = [ego]
    lane = ego.lane
    s = lane.local_coordinates(ego.position)[0]
    chaser = TrafficVehicle(u.road, lane.position(s - 12.0, 0.0), lane.heading_at(s - 12.0), 20.0)
    chaser.target_speed = 20.0
    u.road.vehicles.append(chaser)
    for _ in range(10):
        _, _, terminated, _, info = env.step(np.array([-1.0, 0.0]))
        if terminated:
            break
    assert info["crashed"] and info["failure"] == "struck_from_behind"


def test_the_shared_scene_is_the_scene_of_the_current_step():
    """The scene computed once per step (observation, info, the scripted drivers) is never stale:
    after every step and reset it gives the observation a fresh computation gives."""
    from mtsafe_bench.sim.drivers import RuleBasedDriver

    env = gym.make("mtsafe_bench/MediumMean-v0")
    u, driver = env.unwrapped, RuleBasedDriver()
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        for _ in range(15):
            assert np.array_equal(obs, u.observe())
            assert u.current_scene() is u.current_scene()
            obs, _, terminated, truncated, _ = env.step(driver.act(env))
            if terminated or truncated:
                break


def test_truncation_at_the_horizon():
    env = gym.make("mtsafe_bench/MediumSparse-v0", config={"horizon": 4})
    env.reset(seed=0)
    flags = [env.step(np.array([-1.0, 0.0]))[2:4] for _ in range(4)]
    assert flags[-1] == (False, True)
    assert all(f == (False, False) for f in flags[:-1])


@pytest.mark.parametrize("name", ["EasyDense", "MediumDense", "HardDense"])
def test_vectorised_neighbour_search_matches_highway_env(name):
    """Our numpy neighbour search must pick exactly the vehicles highway-env's loop picks."""
    from highway_env.road.road import Road

    env = gym.make(f"mtsafe_bench/{name}-v0")
    env.reset(seed=4)
    road = env.unwrapped.road
    checked = 0
    for _ in range(15):
        env.step(np.array([0.4, 0.0]))
        for v in road.vehicles:
            for lane_index in [v.lane_index, *road.network.side_lanes(v.lane_index)]:
                assert road.neighbour_vehicles(v, lane_index) == Road.neighbour_vehicles(road, v, lane_index)
                checked += 1
    assert checked > 100


def test_towing_that_watches_only_the_cars_that_may_go_changes_no_bit(monkeypatch):
    """`_manage_traffic` looks only at the crashed, slow, leaving or clocked cars where the road's
    arrays equal the objects: the episodes (wrecks and stuck cars towed, cars leaving the map, new
    ones fed in clear of the others) are those of looking at every car's object."""
    from mtsafe_bench.sim.drivers import AGGRESSIVE, RuleBasedDriver
    from mtsafe_bench.sim.traffic import SpatialRoad

    def episode():
        env = SafeDrivingEnv("MediumDense")
        env.reset(seed=2)
        driver, out, towed = RuleBasedDriver(AGGRESSIVE, seed=2), [], 0
        for _ in range(150):
            before = set(map(id, env.road.vehicles))
            obs, reward, terminated, truncated, info = env.step(driver.act(env))
            towed += len(before - set(map(id, env.road.vehicles)))
            out.append((obs.tobytes(), reward, info["cost"], info["vehicles"],
                        [(v.crash_time, v.stopped_time) for v in env.road.vehicles if v is not env.vehicle]))
            if terminated or truncated:
                break
        return out, towed

    watched, towed = episode()
    monkeypatch.setattr(SpatialRoad, "current_arrays", lambda road: None)
    assert episode() == (watched, towed)
    assert towed >= 3
