import math

import pytest

from mtsafe_bench.sim.costs import CostConfig, RewardConfig, step_costs, step_reward, time_headway

COST = CostConfig()
REWARD = RewardConfig()


def test_no_cost_for_a_lawful_distant_driver():
    costs = step_costs(False, False, speed=10.0, speed_limit=12.0, headway=math.inf, cfg=COST)
    assert sum(costs.values()) == 0.0


def test_over_speed_grows_with_relative_excess():
    c10 = step_costs(False, False, 11.0, 10.0, math.inf, COST)["over_speed"]
    c30 = step_costs(False, False, 13.0, 10.0, math.inf, COST)["over_speed"]
    assert c10 == pytest.approx(COST.over_speed * 0.1)
    assert c30 == pytest.approx(3 * c10)


def test_proximity_is_linear_below_the_safe_headway():
    at = lambda h: step_costs(False, False, 5.0, 10.0, h, COST)["proximity"]  # noqa: E731
    assert at(COST.safe_headway) == 0.0
    assert at(0.0) == pytest.approx(COST.proximity)
    assert at(COST.safe_headway / 2) == pytest.approx(COST.proximity / 2)


def test_terminal_events_cost_their_weights():
    costs = step_costs(True, True, 0.0, 10.0, math.inf, COST)
    assert costs["collision"] == COST.collision and costs["off_road"] == COST.off_road


def test_time_headway():
    assert time_headway(20.0, 10.0) == pytest.approx(2.0)
    assert time_headway(-1.0, 10.0) == 0.0
    assert time_headway(math.inf, 10.0) == math.inf
    assert time_headway(0.0, 0.0) == math.inf  # a standing car is at no headway risk


def test_reward_prefers_speed_per_metre_and_pays_the_arrival_bonus():
    slow = step_reward(10.0, 200.0, speed=5.0, speed_limit=10.0, arrived=False, cfg=REWARD)
    fast = step_reward(10.0, 200.0, speed=10.0, speed_limit=10.0, arrived=False, cfg=REWARD)
    capped = step_reward(10.0, 200.0, speed=40.0, speed_limit=10.0, arrived=False, cfg=REWARD)
    assert slow < fast < capped
    full = REWARD.route_reward * (1 + REWARD.speed_bonus * REWARD.speed_bonus_cap)
    assert capped == pytest.approx(full * 10.0 / 200.0)
    # the same fraction of a longer route earns the same: reward does not grow with route length
    assert step_reward(20.0, 400.0, 10.0, 10.0, False, REWARD) == pytest.approx(fast)
    assert step_reward(0.0, 200.0, 0.0, 10.0, True, REWARD) == REWARD.arrival_bonus
