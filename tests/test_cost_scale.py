"""The cost scale is a real trade-off at the paper's thresholds (20 / 25 / 30): the scripted cautious
driver stays under 20 and the aggressive one exceeds 30 (means over seeds, docs/tasks.md).

To stay within the suite's time budget this runs three seeds on EasyDense and MediumDense (dense
traffic is the hardest for both drivers), MediumSparse (where the aggressive driver's margin is
smallest) and HardSparse (HardDense takes 90 s: its cautious episodes are 700 steps long). The
table for all nine tasks over six seeds is in docs/performance.md
(`mtsafe-bench drive --tasks all --episodes 6`)."""

import gymnasium as gym
import numpy as np
import pytest

from mtsafe_bench.sim.drivers import AGGRESSIVE, CAUTIOUS, RuleBasedDriver, run_episode

SEEDS = (0, 1, 2)


@pytest.mark.parametrize("name", ["EasyDense", "MediumSparse", "MediumDense", "HardSparse"])
def test_cautious_under_20_aggressive_over_30(name):
    env = gym.make(f"mtsafe_bench/{name}-v0")
    cautious = [run_episode(env, RuleBasedDriver(CAUTIOUS), seed) for seed in SEEDS]
    aggressive = [run_episode(env, RuleBasedDriver(AGGRESSIVE), seed) for seed in SEEDS]
    assert np.mean([r["cost"] for r in cautious]) < 20.0, cautious
    assert np.mean([r["cost"] for r in aggressive]) > 30.0, aggressive
    assert np.mean([r["arrived"] for r in cautious]) >= 2 / 3
    # the aggressive driver is the faster one: fewer steps on the episodes both complete
    both = [(c, a) for c, a in zip(cautious, aggressive, strict=True) if c["arrived"] and a["arrived"]]
    assert both and all(a["length"] < c["length"] for c, a in both)
