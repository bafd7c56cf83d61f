"""The simulator: the nine tasks, their road layouts and traffic on highway-env, the route-frame
observation, the reward and cost, the Gymnasium environment and its registration, and the scripted
drivers. It imports only `mtsafe_bench.common`."""
