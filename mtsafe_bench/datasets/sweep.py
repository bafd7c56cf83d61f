"""The behaviour sweep of the datasets: driver parameters from cautious to aggressive, in
stratified blocks of episodes (docs/datasets.md)."""

from __future__ import annotations

import numpy as np

from mtsafe_bench.sim.drivers import DriverParams

SWEEP_BLOCK = 6  # episodes per stratified block of aggressiveness levels
SWEEP_JITTER = 0.12  # std of each parameter's own deviation from the episode's level
SWEEP_RANGES = {  # parameter: (value at level 0 = cautious, value at level 1 = aggressive)
    "speed_factor": (0.7, 2.0),
    "max_acceleration": (1.5, 3.5),
    "comfort_braking": (3.0, 5.0),
    "time_gap": (2.0, 0.4),
    "min_gap": (5.0, 2.0),
    "yield_horizon": (4.0, 0.0),
    "path_margin": (1.0, 0.3),
}
SWEEP_NOISES = (0.02, 0.05, 0.1)
NEVER_YIELD_ABOVE = 0.85  # a parameter level beyond which the driver does not give way at all


def sweep_policy(level: float, rng: np.random.Generator) -> DriverParams:
    """A behaviour policy of aggressiveness `level` in [0, 1], from slow and safe to fast and costly.

    As DSRL swept acceleration x target speed for MetaDrive, this sweeps target speed factor,
    acceleration, braking, time gap, minimum gap, give-way horizon and lateral margin together: each
    parameter sits at the episode's level plus its own Gaussian deviation, so the data covers the
    space around the cautious-to-aggressive diagonal. A grid over the parameters independently
    was tried first: one cautious parameter (a long time gap, say) suppresses the cost of every
    other aggressive one, so most settings were safe and reward barely tracked cost.
    """
    values = {}
    for name, (cautious, aggressive) in SWEEP_RANGES.items():
        u = float(np.clip(level + rng.normal(0.0, SWEEP_JITTER), 0.0, 1.0))
        values[name] = cautious + u * (aggressive - cautious)
        if name == "yield_horizon" and u > NEVER_YIELD_ABOVE:
            values[name] = 0.0
    return DriverParams(**values, noise=float(rng.choice(SWEEP_NOISES)))


SWEEP_WARP = 0.8  # levels are u ** 0.8: a little more of the sweep at the costly end, where traffic damps cost


def sweep_levels(rng: np.random.Generator) -> np.ndarray:
    """The aggressiveness levels of one block of episodes: one in each of SWEEP_BLOCK equal strata
    of [0, 1] (warped by SWEEP_WARP), in random order, so every whole block spans the sweep."""
    return ((rng.permutation(SWEEP_BLOCK) + rng.uniform(size=SWEEP_BLOCK)) / SWEEP_BLOCK) ** SWEEP_WARP
