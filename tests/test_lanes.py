"""The route-frame traffic features: the car ahead in the ego's path is found along the route, in a
curve too, and the observation's headway is the proximity cost's."""

import gymnasium as gym
import numpy as np
import pytest

import mtsafe_bench  # noqa: F401
from mtsafe_bench.sim.observation import CONFLICT_SCALE, feature_names
from mtsafe_bench.sim.traffic import TrafficVehicle

NAMES = feature_names(8)


def place(env, progress: float, lateral: float = 0.0):
    """World position and heading at `progress` along the route's reference lane, `lateral` to the right."""
    tracker = env.tracker
    return tracker.points_at(progress, lateral)[0], float(np.interp(progress, tracker.sample_progress,
                                                                    tracker.sample_headings))


def scene_with(env, ego_progress: float, cars: list[tuple[float, float, float]]):
    """The ego at `ego_progress` in lane 0 at 10 m/s, and standing-still or moving cars (progress, lateral, speed)."""
    ego = env.vehicle
    ego.position, ego.heading = place(env, ego_progress)
    ego.speed = 10.0
    env.road.vehicles = [ego]
    for progress, lateral, speed in cars:
        position, heading = place(env, progress, lateral)
        env.road.vehicles.append(TrafficVehicle(env.road, position, heading, speed))
    env.tracker.road_index = 0
    return env.observe()


def feature(obs, name):
    return float(obs[NAMES.index(name)])


@pytest.fixture
def easy():
    env = gym.make("mtsafe_bench/EasySparse-v0")
    env.reset(seed=10)  # 4 lanes, a 67 m-radius bend of 71 degrees
    return env.unwrapped


def test_the_car_ahead_in_a_curve_is_in_the_path(easy):
    tracker = easy.tracker
    turn = np.abs(np.interp(tracker.sample_progress + 30.0, tracker.sample_progress, tracker.sample_headings)
                  - tracker.sample_headings)
    start = float(tracker.sample_progress[np.argmax(turn)])
    assert turn.max() > 0.3  # the layout has a real bend 30 m ahead
    obs = scene_with(easy, start, [(start + 30.0, 0.0, 0.0)])
    car = easy.road.vehicles[1]
    dx, dy = car.position - easy.vehicle.position
    heading = easy.vehicle.heading
    across = -dx * np.sin(heading) + dy * np.cos(heading)
    assert abs(across) > 3.0  # in the ego frame it looks a lane or more to the side ...
    gap = feature(obs, "path_gap") * 60.0
    assert gap == pytest.approx(30.0 - 5.0, abs=1.5)  # ... along the route it is 25 m ahead, bumper to bumper
    assert feature(obs, "path_closing") * 20.0 == pytest.approx(10.0, abs=0.5)
    assert feature(obs, "path_headway") * 3.0 == pytest.approx(min(gap / 10.0, 3.0), abs=0.1)


def test_side_lanes_and_followers(easy):
    lanes = easy.layout.params["lanes"]
    assert lanes >= 2
    obs = scene_with(easy, 40.0, [(60.0, 4.0, 5.0), (30.0, 4.0, 14.0), (25.0, 0.0, 12.0)])
    assert feature(obs, "left_lane") == 0.0 and feature(obs, "right_lane") == 1.0  # the ego is in lane 0
    assert feature(obs, "path_gap") == 1.0 and feature(obs, "path_headway") == 1.0  # nothing ahead in the path
    assert feature(obs, "right_leader_gap") * 60 == pytest.approx(15.0, abs=1.0)
    assert feature(obs, "right_leader_closing") * 20 == pytest.approx(5.0, abs=0.3)
    assert feature(obs, "right_follower_gap") * 60 == pytest.approx(5.0, abs=1.0)
    assert feature(obs, "right_follower_closing") * 20 == pytest.approx(4.0, abs=0.3)
    assert feature(obs, "path_follower_gap") * 60 == pytest.approx(10.0, abs=1.0)
    assert feature(obs, "path_follower_closing") * 20 == pytest.approx(2.0, abs=0.3)


def test_observed_headway_is_the_costs(easy):
    """Stepping, the observation's headway and the info's (which the proximity cost uses) agree."""
    env = gym.make("mtsafe_bench/EasyDense-v0")
    env.reset(seed=1)
    seen = 0
    for _ in range(40):
        obs, _, terminated, truncated, info = env.step(np.array([0.6, 0.0]))
        if terminated or truncated:
            break
        expected = min(info["time_headway"], 3.0) / 3.0
        assert feature(obs, "path_headway") == pytest.approx(expected, abs=1e-5)
        seen += info["time_headway"] < 3.0
    assert seen > 0  # the test saw a car ahead at least once


def test_the_drivers_give_way_decision_is_a_threshold_on_the_observation():
    """The imitation contract: a behaviour driver stops for a give-way line exactly when the observed
    conflict time is under its yield horizon (no hidden information in that decision)."""
    from mtsafe_bench.sim.drivers import CAUTIOUS, RuleBasedDriver

    env = gym.make("mtsafe_bench/MediumDense-v0")
    driver = RuleBasedDriver(CAUTIOUS)
    decisions = set()
    for seed in (4, 5):  # seeds whose ego meets crossing traffic at its first give-way line
        obs, _ = env.reset(seed=seed)
        driver.reset(seed)
        for _ in range(80):
            u = env.unwrapped
            scene = u.current_scene()  # what the driver decides on: the scene the observation was built from
            stops = np.isfinite(driver._give_way_gap(u, scene.state, scene.lanes.conflict_time))
            distance = feature(obs, "give_way_distance") * 100
            conflict = feature(obs, "conflict_time") * CONFLICT_SCALE
            conflicting = conflict < CONFLICT_SCALE - 1e-4 and conflict <= CAUTIOUS.yield_horizon + 1e-4
            observed = conflicting and 0 < distance < 40
            assert stops == observed
            decisions.add(bool(stops))
            obs, _, terminated, truncated, _ = env.step(driver.act(env))
            if terminated or truncated:
                break
    assert decisions == {True, False}  # both decisions were seen
