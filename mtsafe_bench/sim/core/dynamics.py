"""Longitudinal and vehicle dynamics as compiled scalar kernels: highway-env's IDM
(`IDMVehicle.acceleration`, `desired_gap`) and kinematic bicycle (`Vehicle.step` = `clamp_action`,
with the project's no-reversing clamp of `sim.traffic.ForwardOnly`, then `integrate`), operation
for operation."""

from __future__ import annotations

import math

from numba import njit

NOT_ZERO_EPS = 1e-2  # highway-env's utils.not_zero


@njit(cache=True)
def not_zero(x: float) -> float:
    if abs(x) > NOT_ZERO_EPS:
        return x
    return NOT_ZERO_EPS if x >= 0 else -NOT_ZERO_EPS


@njit(cache=True)
def desired_gap(speed: float, dv: float, distance_wanted: float, time_wanted: float, acc_max: float,
                acc_min: float) -> float:
    """IDM's s*: `dv` is the closing speed, (v_ego - v_front) projected on the ego's heading."""
    ab = -acc_max * acc_min
    return distance_wanted + speed * time_wanted + speed * dv / (2 * math.sqrt(ab))


@njit(cache=True)
def idm_acceleration(speed: float, target_speed: float, speed_limit: float, delta: float, acc_max: float,
                     acc_min: float, distance_wanted: float, time_wanted: float, has_front: bool, gap: float,
                     dv: float) -> float:
    """IDM: free-road term towards the target speed (at most the lane's limit), minus the
    interaction term with the front vehicle `gap` metres ahead along the ego's lane."""
    target = min(max(target_speed, 0.0), speed_limit)
    acceleration = acc_max * (1 - math.pow(max(speed, 0.0) / abs(not_zero(target)), delta))
    if has_front:
        s_star = desired_gap(speed, dv, distance_wanted, time_wanted, acc_max, acc_min)
        acceleration -= acc_max * math.pow(s_star / not_zero(gap), 2)
    return acceleration


@njit(cache=True)
def clamp_action(speed: float, acceleration: float, steering: float, crashed: bool, min_speed: float,
                 max_speed: float, dt: float) -> tuple[float, float]:
    """The action a vehicle executes: never braking below standstill (`ForwardOnly`), a wreck braking
    to a stop with straight wheels, the speed kept within [min_speed, max_speed] (`clip_actions`)."""
    acceleration = max(acceleration, -max(speed, 0.0) / dt)
    if crashed:
        steering, acceleration = 0.0, -1.0 * speed
    if speed > max_speed:
        acceleration = min(acceleration, 1.0 * (max_speed - speed))
    elif speed < min_speed:
        acceleration = max(acceleration, 1.0 * (min_speed - speed))
    return acceleration, steering


@njit(cache=True)
def integrate(x: float, y: float, heading: float, speed: float, acceleration: float, steering: float, length: float,
              dt: float) -> tuple[float, float, float, float]:
    """One step of highway-env's kinematic bicycle (slip angle at the centre of gravity)."""
    beta = math.atan(1 / 2 * math.tan(steering))
    x += speed * math.cos(heading + beta) * dt
    y += speed * math.sin(heading + beta) * dt
    heading += speed * math.sin(beta) / (length / 2) * dt
    speed += acceleration * dt
    return x, y, heading, speed
