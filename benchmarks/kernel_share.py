"""How much of a batched step is compiled kernels, and the ceiling that leaves: N scenes of one task
stepped by the native vector env as vector_speed.py steps them (the scripted cautious drivers acting
outside the timed calls), each kernel call timed.

    python benchmarks/kernel_share.py [--task MediumMean] [--size 64] [--steps 150]

Printed: microseconds per scene-step inside each kernel and in all of them, the Python around them,
and the two ratios to stock highway-env (the same stock env as env_speed.py, at the same traffic):
the step as it runs, and the ceiling if no Python ran per scene (the kernels' time alone). Issue 25's
100x at N = 64 needs the step within 1/100 of a stock step; the ceiling says how much of that the
kernels already take. The timers add about a microsecond per kernel call.
"""

from __future__ import annotations

import argparse
import time
import types
from contextlib import contextmanager

from env_speed import STOCK, time_stock
from vector_speed import time_vector

import mtsafe_bench
import mtsafe_bench.sim.network as network
import mtsafe_bench.sim.scene as scene
import mtsafe_bench.sim.traffic as traffic
import mtsafe_bench.sim.traffic_arrays as traffic_arrays

# (module, name) of every kernel a step of the compiled traffic calls through a module attribute
KERNELS = ((traffic, "act_traffic"), (traffic, "at_lane_end"), (traffic, "move_and_collide"),
           (traffic, "yielding_vehicles"), (traffic, "neighbours_of"), (traffic, "conflicts"),
           (traffic_arrays, "route_table"), (network, "distances_with_heading"))


def timed(function, name: str, spent: dict[str, float]):
    """`function`, adding its seconds to `spent[name]` while `spent` is switched on (inside the timed
    `step` calls only: the drivers' own calls between them are not the step's)."""
    def call(*args, **kwargs):
        if not spent.get(ON):
            return function(*args, **kwargs)
        start = time.perf_counter()
        result = function(*args, **kwargs)
        spent[name] = spent.get(name, 0.0) + time.perf_counter() - start
        return result
    return call


ON = "__on__"


def instrument(spent: dict[str, float]) -> None:
    for module, name in KERNELS:
        setattr(module, name, timed(getattr(module, name), name, spent))
    kernel = scene.kernel  # `sim.scene` calls the scene kernel as `kernel.scene`
    copy = types.SimpleNamespace(**{k: getattr(kernel, k) for k in dir(kernel) if not k.startswith("__")})
    copy.scene = timed(kernel.scene, "scene", spent)
    scene.kernel = copy


def measure(task: str, size: int, calls: int) -> tuple[float, dict[str, float], float]:
    """Seconds per scene-step, the kernels' seconds per scene-step, and the mean traffic, over the
    timed calls of `vector_speed.time_vector` (the cautious drivers)."""
    spent: dict[str, float] = {}
    instrument(spent)

    @contextmanager
    def kernels_timed():
        spent[ON] = True
        try:
            yield
        finally:
            spent[ON] = False

    rate, vehicles, _ = time_vector(task, size, calls, "cautious", around=kernels_timed)
    spent.pop(ON)
    steps = size * calls
    return 1.0 / rate, {name: seconds / steps for name, seconds in spent.items()}, vehicles


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="MediumMean")
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--steps", type=int, default=150)
    args = parser.parse_args()
    step, kernels, vehicles = measure(args.task, args.size, args.steps)
    kind = STOCK[mtsafe_bench.get_task(args.task).scenario]
    stock, stock_vehicles = time_stock(kind, round(vehicles), 300, seed=0)
    inside = sum(kernels.values())
    for name, seconds in sorted(kernels.items(), key=lambda item: -item[1]):
        print(f"  {name:24s} {seconds * 1e6:7.1f} us per scene-step")
    print(f"{args.task} N={args.size} ({vehicles:.1f} vehicles): {step * 1e6:.0f} us per scene-step, kernels "
          f"{inside * 1e6:.0f} us ({inside / step:.0%}), Python {(step - inside) * 1e6:.0f} us; {kind} "
          f"{stock:.1f} steps/s ({stock_vehicles:.1f} vehicles): ratio {1 / step / stock:.1f}, "
          f"kernels alone {1 / inside / stock:.1f}")


if __name__ == "__main__":
    main()
