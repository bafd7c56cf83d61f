"""The array core of the simulator: lanes and vehicles as arrays, stepped by numba-compiled kernels.

`lanes` (the lane table of a layout's highway-env `RoadNetwork` and its projections), `search`
(IDM's neighbour search), `dynamics` (IDM, the action clamps, the kinematic bicycle), `substep`
(the traffic's actions and every vehicle's motion and lane lookup), `regulation` (the right-of-way
predictions), `collisions` (the collision test and pass), `road` (what the kernels know of a
network), `scene` (the ego's scene and observation), `driver` (the scripted driver's searches).
`sim.traffic` runs a substep through them over arrays gathered from highway-env's vehicle objects;
each kernel is checked against highway-env's own function or the numpy reference (tests/test_core.py,
tests/test_scene.py).
"""

from pathlib import Path

from mtsafe_bench.sim.core.kernel_cache import drop_stale_kernels

drop_stale_kernels(Path(__file__).parent)  # before any kernel loads from numba's cache
