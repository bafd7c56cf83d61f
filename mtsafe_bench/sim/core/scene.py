"""The ego's scene in one compiled call: where it is on its route, the traffic along the route and
beside it, the crossing cars and the give-way conflict, and the 95-float observation.

The same formulas as the numpy reference (`sim.route.RouteTracker.locate`, `sim.lanes.lane_traffic`,
`sim.observation.build_observation`, which the objects simulation still runs), operation by
operation, with libm's `atan2` where the reference uses numpy's SIMD `arctan2` and a product sum
where it uses BLAS's `dot`: the two agree to rounding (tests/test_scene.py), not to the bit, so the
compiled scene is its own dataset generator version. The constants come in `params` (its layout
below, filled by `sim.scene`) so that the kernel does not import the modules that define them.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit
from numba.core import types
from numba.extending import intrinsic

from mtsafe_bench.sim.core import lanes as table
from mtsafe_bench.sim.core.lanes import LENGTH, SPEED_LIMIT, WIDTH, heading_at, wrap_to_pi
from mtsafe_bench.sim.core.regulation import predict
from mtsafe_bench.sim.core.route import project, side_traffic

# layout of `params`
(REACH, PATH_MARGIN, PATH_HALF_WIDTH, LANE_WIDTH, CROSSING_RANGE, CONFLICT_RANGE, CONFLICT_DISTANCE,
 GIVE_WAY_RANGE, OFF_ROAD_MARGIN, SPEED_SCALE, POSITION_SCALE, VELOCITY_SCALE, GOAL_SCALE, JUNCTION_SCALE,
 GAP_SCALE, HEADWAY_SCALE, CONFLICT_SCALE, CLEARANCE_SCALE, AIM_SCALE, STANDSTILL) = range(20)
PARAMS = 20
# layout of the returned `numbers`: the route state, then the lane traffic's scalars
(ROAD_INDEX, LANE_ID, LANES, LONGITUDINAL, LATERAL, HEADING_ERROR, PROGRESS, ON_ROAD, ROUTE_SPEED_LIMIT,
 PATH_CLEARANCE, HEADWAY_GAP, CROSSING_GAP, CROSSING_CLEARANCE, CONFLICT_TIME, HEADWAY) = range(15)
NUMBERS = 15


@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c rounded once (LLVM's `llvm.fma`)."""
    signature = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, sig, args):
        double = ir.DoubleType()
        function = builder.module.declare_intrinsic("llvm.fma", [double], ir.FunctionType(double, [double] * 3))
        return builder.call(function, args)

    return signature, codegen


@njit(cache=True)
def dot2(a0, a1, b0, b1):
    """numpy's BLAS `dot` of (a0, a1) and (b0, b1), rounded as it rounds: an fma accumulator that
    starts from +0 (so that -0 products sum to +0), and likewise its (n, 2) x (2, 2) `matmul`."""
    return fma(a1, b1, fma(a0, b0, 0.0))


@njit(cache=True)
def dot2_single(a0, a1, b0, b1):
    """numpy's (1, 2) x (2, 2) `matmul`, a vector-matrix product that sums the other way round."""
    return fma(a0, b0, fma(a1, b1, 0.0))


@njit(cache=True)
def lane_coordinates(rows, lane, x, y):
    """highway-env's `local_coordinates` with `sim.portable`'s rounding: `np.dot` of a straight lane
    as an fma chain, and of a circular one libm's `atan2` and `np.linalg.norm`."""
    dx, dy = x - rows[lane, table.X0], y - rows[lane, table.Y0]
    a, b = rows[lane, table.A], rows[lane, table.B]
    if rows[lane, table.KIND] == table.STRAIGHT:  # (a, b): the direction
        return dot2(dx, dy, a, b), dot2(dx, dy, -b, a)
    phi = b + wrap_to_pi(math.atan2(dy, dx) - b)  # a: the radius, b: the start phase
    radius = math.sqrt(dot2(dx, dy, dx, dy))
    sign = rows[lane, table.SIGN]
    return sign * (phi - b) * a, sign * (a - radius)


@njit(cache=True)
def locate(rows, route_rows, offsets, nominal, road_index, x, y, heading, off_road_margin):
    """`RouteTracker.locate`: the lowest-scoring lane of the current and next two roads (the first of
    equals); (road, lane id, lanes, s, r, heading error, progress, on road, speed limit)."""
    best, bk, bl, bs, br = np.inf, -1, -1, 0.0, 0.0
    for k in range(road_index, min(road_index + 3, route_rows.shape[0])):
        for lane_id in range(route_rows.shape[1]):
            row = route_rows[k, lane_id]
            if row < 0:
                break
            s, r = lane_coordinates(rows, row, x, y)
            beyond = max(s - rows[row, LENGTH], 0.0) + max(-s, 0.0)
            score = abs(r) + beyond + 0.5 * abs(wrap_to_pi(heading - heading_at(rows, row, s)))
            if bk < 0 or score < best:
                best, bk, bl, bs, br = score, k, lane_id, s, r
    row = route_rows[bk, bl]
    lanes = 0
    while lanes < route_rows.shape[1] and route_rows[bk, lanes] >= 0:
        lanes += 1
    length = rows[row, LENGTH]
    fraction = min(max(bs / length, 0.0), 1.0)
    past_end = bk == route_rows.shape[0] - 1 and bs > length
    on_road = abs(br) <= rows[row, WIDTH] / 2 + off_road_margin and (past_end or -2.0 < bs < length + 2.0)
    heading_error = wrap_to_pi(heading - heading_at(rows, row, bs))
    return (bk, bl, lanes, bs, br, heading_error, offsets[bk] + fraction * nominal[bk], on_road,
            rows[row, SPEED_LIMIT])


@njit(cache=True)
def distance_to_give_way(progress, starts, ends):
    """`RouteTracker.distance_to_give_way`: 0 on a give-way road, else metres to the next one, inf if none."""
    ahead = np.inf
    for i in range(starts.shape[0]):
        if starts[i] <= progress < ends[i]:
            return 0.0
        if starts[i] > progress:
            ahead = min(ahead, starts[i] - progress)
    return ahead


@njit(cache=True)
def speed_limit_ahead(progress, reach, sample_progress, sample_limits):
    """`RouteTracker.speed_limit_ahead`: the lowest limit sampled from `progress` to `reach`, the
    route's last if none is sampled there."""
    limit, found = sample_limits[-1], False
    for q in range(sample_progress.shape[0]):
        if progress <= sample_progress[q] <= reach:
            limit = sample_limits[q] if not found else min(limit, sample_limits[q])
            found = True
    return limit


@njit(cache=True)
def points_at(progress, lateral, sample_progress, sample_points, sample_normals):
    """`RouteTracker.points_at`: world points `lateral` metres right of the reference line."""
    out = np.empty((progress.shape[0], 2))
    for i in range(2):
        out[:, i] = np.interp(progress, sample_progress, sample_points[:, i])
    if lateral != 0.0:
        for i in range(2):
            out[:, i] = out[:, i] + lateral * np.interp(progress, sample_progress, sample_normals[:, i])
    return out


@njit(cache=True)
def footprints(points, headings, lengths, widths, sample_points, sample_normals, sample_progress, sample_headings):
    """`sim.lanes.footprints`: progress, lateral offset, half extents along and across the route, and
    the route's heading there."""
    progress, lateral = project(points, sample_points, sample_normals, sample_progress)
    route_heading = np.interp(progress, sample_progress, sample_headings)
    relative = headings - route_heading
    along = np.abs(np.cos(relative)) * lengths / 2 + np.abs(np.sin(relative)) * widths / 2
    across = np.abs(np.sin(relative)) * lengths / 2 + np.abs(np.cos(relative)) * widths / 2
    return progress, lateral, along, across, route_heading


@njit(cache=True)
def _clip_unit(x):
    """np.clip(x, -1, 1), NaN kept."""
    return x if x != x else min(max(x, -1.0), 1.0)


@njit(cache=True)
def scene(rows, route_rows, offsets, nominal, road_index, sample_progress, sample_points, sample_normals,
          sample_headings, sample_limits, give_way_starts, give_way_ends, route_length, ego, positions, headings,
          lengths, widths, speeds, vehicles, route_start, route_lanes, crossing_times, conflict_times,
          lookahead, observed, params):
    """The scene of `sim.scene.compiled_scene`. `ego`: x, y, heading, speed, length, width; the
    others' arrays hold the road's other vehicles first (`vehicles` of them, with their routes as
    `route_start`/`route_lanes` rows for the predictions), then the obstacles. Returns the numbers
    (layout above), `exists` and the four per-side arrays, the crossing ghosts (x, y, heading,
    length, width; one row per vehicle and crossing time), the others' velocities and the
    observation (float32)."""
    p = params
    ex, ey, eh, ev, elen, ewid = ego[0], ego[1], ego[2], ego[3], ego[4], ego[5]
    # highway-env's `velocity`: the speed times (cos, sin) of the heading
    velocities = np.empty((speeds.shape[0], 2))
    for j in range(speeds.shape[0]):
        velocities[j, 0], velocities[j, 1] = speeds[j] * math.cos(headings[j]), speeds[j] * math.sin(headings[j])
    k, lane_id, lanes, s, r, heading_error, progress, on_road, speed_limit = locate(
        rows, route_rows, offsets, nominal, road_index, ex, ey, eh, p[OFF_ROAD_MARGIN])
    numbers = np.empty(NUMBERS)
    numbers[ROAD_INDEX], numbers[LANE_ID], numbers[LANES] = k, lane_id, lanes
    numbers[LONGITUDINAL], numbers[LATERAL], numbers[HEADING_ERROR] = s, r, heading_error
    numbers[PROGRESS], numbers[ON_ROAD], numbers[ROUTE_SPEED_LIMIT] = progress, on_road, speed_limit
    lw = p[LANE_WIDTH]
    ego_lateral = lane_id * lw + r

    # -- the traffic along the route (sim.lanes.lane_traffic)
    exists = np.zeros(3, dtype=np.bool_)
    for i in range(3):
        exists[i] = 0 <= lane_id + i - 1 < lanes
    n = positions.shape[0]
    distance = np.empty(n)  # from the ego, every range test's (numpy's `norm(axis=1)` rounds the same)
    for j in range(n):
        dx, dy = positions[j, 0] - ex, positions[j, 1] - ey
        distance[j] = math.sqrt(dx * dx + dy * dy)
    idx = np.flatnonzero(distance < p[REACH])
    count = idx.shape[0]
    near_positions, near_velocities = np.empty((count, 2)), np.empty((count, 2))
    near_headings, near_lengths, near_widths = np.empty(count), np.empty(count), np.empty(count)
    for c in range(count):
        j = idx[c]
        near_positions[c, 0], near_positions[c, 1] = positions[j, 0], positions[j, 1]
        near_velocities[c, 0], near_velocities[c, 1] = velocities[j, 0], velocities[j, 1]
        near_headings[c], near_lengths[c], near_widths[c] = headings[j], lengths[j], widths[j]
    fp, fl, along, across, fh = footprints(near_positions, near_headings, near_lengths, near_widths, sample_points,
                                           sample_normals, sample_progress, sample_headings)
    ahead = fp - progress
    gaps = np.abs(ahead) - elen / 2 - along
    speed_along = near_velocities[:, 0] * np.cos(fh) + near_velocities[:, 1] * np.sin(fh)
    room = np.abs(fl - ego_lateral) - ewid / 2 - across
    leader_gap, leader_closing, follower_gap, follower_closing, path_clearance, headway_gap = side_traffic(
        ahead, gaps, fl, room, speed_along, near_lengths, ego_lateral, ev, elen, lane_id, exists, p[PATH_MARGIN],
        p[PATH_HALF_WIDTH], lw)

    # -- crossing cars (sim.lanes.crossing_ghosts, crossing_gap)
    crossing = np.zeros(vehicles, dtype=np.bool_)
    for j in range(vehicles):
        crossing[j] = (speeds[j] >= 1.0 and abs(math.sin(headings[j] - eh)) >= 0.5
                       and not distance[j] > p[CROSSING_RANGE])
    ghosts = _predicted(rows, route_start, route_lanes, positions, headings, speeds, lengths, widths,
                        np.flatnonzero(crossing), crossing_times)
    crossing_gap, crossing_room = np.inf, np.inf
    if ghosts.shape[0]:
        gp, gl, g_along, g_across, _ = footprints(ghosts[:, :2].copy(), ghosts[:, 2].copy(), ghosts[:, 3].copy(),
                                                  ghosts[:, 4].copy(), sample_points, sample_normals,
                                                  sample_progress, sample_headings)
        best = -1
        best_gap = np.inf
        for g in range(ghosts.shape[0]):
            g_ahead = gp[g] - progress
            g_room = abs(gl[g] - ego_lateral) - ewid / 2 - g_across[g]
            if g_ahead > 0 and g_room < p[PATH_MARGIN]:
                gap = g_ahead - g_along[g] - elen / 2
                if best < 0 or gap < best_gap:
                    best, best_gap, crossing_room = g, gap, g_room
        if best >= 0:
            crossing_gap, crossing_room = max(best_gap, 0.0), max(crossing_room, 0.0)
        else:
            crossing_room = np.inf

    # -- the give-way conflict (sim.lanes.conflict_time)
    give_way = distance_to_give_way(progress, give_way_starts, give_way_ends)
    conflict = np.inf
    if 0.0 < give_way < p[GIVE_WAY_RANGE]:
        go_speed = max(ev, 0.5 * speed_limit)
        along_path = np.maximum(progress + go_speed * conflict_times, progress + give_way)
        path = points_at(along_path, lane_id * lw, sample_progress, sample_points, sample_normals)
        movers = np.zeros(vehicles, dtype=np.bool_)
        for j in range(vehicles):
            movers[j] = speeds[j] >= 0.5 and not distance[j] > p[CONFLICT_RANGE]
        predicted = _predicted(rows, route_start, route_lanes, positions, headings, speeds, lengths, widths,
                               np.flatnonzero(movers), conflict_times)
        steps = conflict_times.shape[0]
        for v in range(predicted.shape[0] // steps):
            for t in range(steps):
                dx, dy = predicted[v * steps + t, 0] - path[t, 0], predicted[v * steps + t, 1] - path[t, 1]
                if math.sqrt(dx * dx + dy * dy) < p[CONFLICT_DISTANCE]:
                    conflict = min(conflict, conflict_times[t])
                    break
    numbers[PATH_CLEARANCE], numbers[HEADWAY_GAP] = path_clearance, headway_gap
    numbers[CROSSING_GAP], numbers[CROSSING_CLEARANCE], numbers[CONFLICT_TIME] = crossing_gap, crossing_room, conflict
    headway = np.inf
    if math.isfinite(headway_gap) and ev >= p[STANDSTILL]:
        headway = max(headway_gap, 0.0) / ev
    numbers[HEADWAY] = headway

    obs = _observation(numbers, exists, leader_gap, leader_closing, follower_gap, follower_closing, give_way, distance,
                       sample_progress, sample_points, sample_normals, sample_headings, sample_limits, route_length,
                       ego, positions, velocities, headings, lookahead, observed, p)
    return numbers, exists, leader_gap, leader_closing, follower_gap, follower_closing, ghosts, velocities, obs


@njit(cache=True)
def _predicted(rows, route_start, route_lanes, positions, headings, speeds, lengths, widths, chosen, times):
    """Rows (x, y, heading, length, width) of the chosen vehicles' predicted positions, vehicle-major."""
    m = times.shape[0]
    out = np.empty((chosen.shape[0] * m, 5))
    if not chosen.shape[0]:
        return out
    starts = np.zeros(chosen.shape[0] + 1, dtype=np.int64)
    for c in range(chosen.shape[0]):
        j = chosen[c]
        starts[c + 1] = starts[c] + route_start[j + 1] - route_start[j]
    lanes = np.empty(starts[-1], dtype=np.int64)
    state = np.empty((chosen.shape[0], 4))
    for c in range(chosen.shape[0]):
        j = chosen[c]
        lanes[starts[c]:starts[c + 1]] = route_lanes[route_start[j]:route_start[j + 1]]
        state[c, 0], state[c, 1], state[c, 2], state[c, 3] = positions[j, 0], positions[j, 1], headings[j], speeds[j]
    px, py, ph = predict(rows, starts, lanes, state, times)
    for c in range(chosen.shape[0]):
        j = chosen[c]
        for t in range(m):
            out[c * m + t, 0], out[c * m + t, 1], out[c * m + t, 2] = px[c, t], py[c, t], ph[c, t]
            out[c * m + t, 3], out[c * m + t, 4] = lengths[j], widths[j]
    return out


@njit(cache=True)
def _observation(numbers, exists, leader_gap, leader_closing, follower_gap, follower_closing, give_way, distance,
                 sample_progress, sample_points, sample_normals, sample_headings, sample_limits, route_length, ego,
                 positions, velocities, headings, lookahead, observed, p):
    """`sim.observation.build_observation`, in its order: ego, route, lane traffic, aim point, vehicles
    (`distance`: each other vehicle's and obstacle's from the ego)."""
    ex, ey, eh, ev = ego[0], ego[1], ego[2], ego[3]
    lw = p[LANE_WIDTH]
    lane_id, lanes, r = numbers[LANE_ID], numbers[LANES], numbers[LATERAL]
    progress, heading_error = numbers[PROGRESS], numbers[HEADING_ERROR]
    out = np.zeros(8 + 2 * lookahead.shape[0] + 3 + 22 + 7 * observed)
    i = 0
    values = (ev / p[SPEED_SCALE], r / lw, math.sin(heading_error), math.cos(heading_error), numbers[ON_ROAD],
              numbers[ROUTE_SPEED_LIMIT] / p[SPEED_SCALE], (lane_id * lw + lw / 2 + r) / (4 * lw),
              ((lanes - lane_id - 1) * lw + lw / 2 - r) / (4 * lw))
    for v in values:
        out[i] = v
        i += 1
    turns = np.interp(progress + lookahead, sample_progress, sample_headings) - eh
    for t in range(turns.shape[0]):
        out[i], out[i + 1] = math.sin(turns[t]), math.cos(turns[t])
        i += 2
    out[i] = speed_limit_ahead(progress, progress + lookahead[-1], sample_progress, sample_limits) / p[SPEED_SCALE]
    out[i + 1] = min(give_way, p[JUNCTION_SCALE]) / p[JUNCTION_SCALE]
    out[i + 2] = min(route_length - progress, p[GOAL_SCALE]) / p[GOAL_SCALE]
    i += 3
    # lane features (sim.observation.lane_features)
    g, closing = leader_gap[1], leader_closing[1]
    out[i] = min(g, p[GAP_SCALE]) / p[GAP_SCALE]
    out[i + 1] = closing / p[VELOCITY_SCALE]
    out[i + 2] = min(numbers[HEADWAY], p[HEADWAY_SCALE]) / p[HEADWAY_SCALE]
    out[i + 3] = closing / max(g, 1.0) if math.isfinite(g) else 0.0
    out[i + 4] = min(numbers[PATH_CLEARANCE], p[CLEARANCE_SCALE]) / p[CLEARANCE_SCALE]
    out[i + 5] = min(follower_gap[1], p[GAP_SCALE]) / p[GAP_SCALE]
    out[i + 6] = follower_closing[1] / p[VELOCITY_SCALE]
    i += 7
    for side in (0, 2):
        out[i] = 1.0 if exists[side] else 0.0
        out[i + 1] = min(leader_gap[side], p[GAP_SCALE]) / p[GAP_SCALE]
        out[i + 2] = leader_closing[side] / p[VELOCITY_SCALE]
        out[i + 3] = min(follower_gap[side], p[GAP_SCALE]) / p[GAP_SCALE]
        out[i + 4] = follower_closing[side] / p[VELOCITY_SCALE]
        i += 5
    out[i] = min(numbers[CROSSING_GAP], p[GAP_SCALE]) / p[GAP_SCALE]
    out[i + 1] = min(numbers[CROSSING_CLEARANCE], p[CLEARANCE_SCALE]) / p[CLEARANCE_SCALE]
    out[i + 2] = min(numbers[CONFLICT_TIME], p[CONFLICT_SCALE]) / p[CONFLICT_SCALE]
    i += 3
    # aim point (sim.observation.aim_point)
    c, s = math.cos(eh), math.sin(eh)
    aim = points_at(np.array([progress + max(6.0, 0.8 * ev)]), lane_id * lw, sample_progress, sample_points,
                    sample_normals)
    ox, oy = aim[0, 0] - ex, aim[0, 1] - ey
    out[i], out[i + 1] = (ox * c + oy * s) / p[AIM_SCALE], (-ox * s + oy * c) / p[AIM_SCALE]
    i += 2
    # the nearest vehicles in the ego frame
    if distance.shape[0]:
        order = np.argsort(distance, kind="mergesort")
        evx, evy = ev * c, ev * s
        chosen = order[:observed]
        seen = 0
        for o in chosen:
            seen += distance[o] < p[POSITION_SCALE]
        for slot in range(seen):
            o = chosen[slot]
            ox, oy = positions[o, 0] - ex, positions[o, 1] - ey
            vx, vy = velocities[o, 0] - evx, velocities[o, 1] - evy
            q = i + 7 * slot
            out[q] = 1.0
            # numpy's `offsets @ to_ego.T`, rounded as its BLAS does
            if seen == 1:
                out[q + 1], out[q + 2] = dot2_single(ox, oy, c, s), dot2_single(ox, oy, -s, c)
                out[q + 3], out[q + 4] = dot2_single(vx, vy, c, s), dot2_single(vx, vy, -s, c)
            else:
                out[q + 1], out[q + 2] = dot2(ox, oy, c, s), dot2(ox, oy, -s, c)
                out[q + 3], out[q + 4] = dot2(vx, vy, c, s), dot2(vx, vy, -s, c)
            out[q + 1], out[q + 2] = out[q + 1] / p[POSITION_SCALE], out[q + 2] / p[POSITION_SCALE]
            out[q + 3], out[q + 4] = out[q + 3] / p[VELOCITY_SCALE], out[q + 4] / p[VELOCITY_SCALE]
            out[q + 5], out[q + 6] = math.sin(headings[o] - eh), math.cos(headings[o] - eh)
    obs = np.empty(out.shape[0], dtype=np.float32)
    for j in range(out.shape[0]):
        obs[j] = _clip_unit(out[j])
    return obs
