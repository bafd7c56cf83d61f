"""The array core of the simulator (issue 25, in progress): every vehicle of a scene as rows of
arrays, stepped by numba-compiled kernels. So far: the lane table built from a layout's highway-env
`RoadNetwork` and its projections, IDM, the kinematic bicycle, the collision test and the neighbour
search, each checked against highway-env's own functions (tests/test_core.py). The environment
still steps highway-env's objects (`sim.traffic`) until the scene-level core replaces them."""
