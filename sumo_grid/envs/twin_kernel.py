"""The twin's background substep as one compiled loop (numba): IDM/MOBIL decisions, then the
kinematic bicycle, for every background vehicle.

``twin_traffic.BatchedTraffic`` does the same model in numpy, about forty array calls per
substep on some 64 vehicles: the call overhead, not the arithmetic, is its cost. Here one
call per substep walks the vehicles in list order, as upstream's ``Road.act`` does, so the
abort of a lane change under way reads the target lanes that earlier vehicles set in the
same substep without ``BatchedTraffic._abort``'s fixed point. The float operations are
upstream's, in upstream's order (highway-env 1.12: ``IDMVehicle.act``/``acceleration``/
``desired_gap``/``change_lane_policy``/``mobil``, ``ControlledVehicle.steering_control``,
``Vehicle.step``/``clip_actions``, ``Road.neighbour_vehicles``, ``StraightLane.on_lane``/
``is_reachable_from``/``distance_with_heading``); the transcendental functions are the C
library's where numpy may use its own vector versions, so a result can differ from the
numpy path in the last bit (``docs/results/twin_traffic_equivalence.md`` measures what that
does to the traffic).

Rows ``0..n-1`` are the background, rows ``n..`` the road's other vehicles (the agents), as
in ``twin_traffic.Scene``. Upstream's parameters come in ``params`` (``PARAMS`` names them)
rather than as globals, so that numba's on-disk cache never holds a stale constant.

Compiled on first use and cached on disk (``cache=True``): the first call in a fresh
checkout compiles for some seconds; later processes load the cache.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

PARAMS = ("ACC_MAX", "COMFORT_ACC_MAX", "COMFORT_ACC_MIN", "DISTANCE_WANTED", "TIME_WANTED",
          "DELTA", "POLITENESS", "LANE_CHANGE_MIN_ACC_GAIN",
          "LANE_CHANGE_MAX_BRAKING_IMPOSED", "LANE_CHANGE_DELAY", "KP_LATERAL", "KP_HEADING",
          "MAX_STEERING_ANGLE", "LENGTH", "MAX_SPEED", "MIN_SPEED", "VEHICLE_LENGTH",
          "NOT_ZERO", "HEADING_WEIGHT", "KP_A")
"""The order of ``params``: upstream's class constants (``twin_traffic.kernel_params``)."""

(ACC_MAX, CAM, CAMIN, D0, TAU, DELTA, POLITENESS, MIN_GAIN, MAX_BRAKING, DELAY, KP_LAT,
 KP_HEAD, MAX_STEER, LENGTH, MAX_SPEED, MIN_SPEED, VEH_LEN, EPS, HW, KP_A) = range(len(PARAMS))

AGENT = ("x", "y", "heading", "speed", "target_speed", "target_lane", "lane", "crashed",
         "impact_x", "impact_y", "has_impact", "length", "max_speed", "steering",
         "acceleration")
"""The columns of ``agents``: an ``MDPVehicle``'s state (lanes as indices into the lanes
given); ``substep`` writes the new state and the action taken into the same columns."""
(AX, AY, AH, AV, ATS, ATL, AL, ACR, AIX, AIY, AHI, ALEN, AMAX, ASTEER, AACC) = range(len(AGENT))


@njit(cache=True)
def _not_zero(x: float, eps: float) -> float:
    if abs(x) > eps:
        return x
    return eps if x >= 0 else -eps


@njit(cache=True)
def _wrap_to_pi(x: float) -> float:
    return ((x + np.pi) % (2 * np.pi)) - np.pi


@njit(cache=True)
def _clip(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)  # np.clip: minimum(maximum(x, lo), hi)


@njit(cache=True)
def _steering(x, y, heading, speed, k, length, lane_y, lane_heading, p):
    """``ControlledVehicle.steering_control`` towards lane ``k``, clipped twice (there and
    by the caller's ``act``)."""
    sp = _not_zero(speed, p[EPS])
    lateral_speed_command = -p[KP_LAT] * (y - lane_y[k])
    heading_command = np.arcsin(_clip(lateral_speed_command / sp, -1.0, 1.0))
    heading_ref = lane_heading[k] + _clip(heading_command, -np.pi / 4, np.pi / 4)
    heading_rate_command = p[KP_HEAD] * _wrap_to_pi(heading_ref - heading)
    slip = np.arcsin(_clip(length / 2 / sp * heading_rate_command, -1.0, 1.0))
    steer = np.arctan(2 * np.tan(slip))
    return _clip(_clip(steer, -p[MAX_STEER], p[MAX_STEER]), -p[MAX_STEER], p[MAX_STEER])


@njit(cache=True)
def _closest_lane(x, y, heading, lane_x0, lane_y, lane_length, lane_heading, p):
    """``RoadNetwork.get_closest_lane_index``: argmin of ``distance_with_heading`` (the
    first of equal distances)."""
    best, arg = 0.0, 0
    for k in range(lane_x0.shape[0]):
        s = x - lane_x0[k]
        d = (abs(y - lane_y[k]) + max(s - lane_length[k], 0.0) + max(0.0 - s, 0.0)
             + p[HW] * abs(_wrap_to_pi(heading - lane_heading[k])))
        if k == 0 or d < best:
            best, arg = d, k
    return arg


@njit(cache=True)
def _bicycle(x, y, heading, speed, steer, acc, crashed, max_speed, length, p, dt):
    """``Vehicle.step`` but the impact (``clip_actions``, then the kinematic bicycle): the
    new x, y, heading, speed and the steering and acceleration applied. An impact adds to
    x and y after the move, which is where upstream adds it."""
    if crashed:
        steer = 0.0
        acc = -1.0 * speed
    if speed > max_speed:
        acc = min(acc, 1.0 * (max_speed - speed))
    elif speed < p[MIN_SPEED]:
        acc = max(acc, 1.0 * (p[MIN_SPEED] - speed))
    beta = np.arctan(1 / 2 * np.tan(steer))
    x = x + speed * np.cos(heading + beta) * dt
    y = y + speed * np.sin(heading + beta) * dt
    heading = heading + speed * np.sin(beta) / (length / 2) * dt
    speed = speed + acc * dt
    return x, y, heading, speed, steer, acc


@njit(cache=True)
def _neighbours(row, k, X, on, lane_x0):
    """``Road.neighbour_vehicles``: front (nearest at or ahead, the last among equals) and
    rear (nearest strictly behind, the first among equals) of ``row`` on lane ``k``."""
    x0 = lane_x0[k]
    s = X[row] - x0
    front, rear = -1, -1
    fs, rs = 0.0, 0.0
    for r in range(X.shape[0]):
        if r == row or not on[k, r]:
            continue
        sv = X[r] - x0
        if s <= sv and (front < 0 or sv <= fs):
            front, fs = r, sv
        if sv < s and (rear < 0 or sv > rs):
            rear, rs = r, sv
    return front, rear


@njit(cache=True)
def _desired_gap(ego, front, V, C, S, p):
    ab = -p[CAM] * p[CAMIN]
    v = V[ego]
    dv = (v * C[ego] - V[front] * C[front]) * C[ego] + (
        v * S[ego] - V[front] * S[front]) * S[ego]
    return p[D0] + v * p[TAU] + v * dv / (2 * np.sqrt(ab))


@njit(cache=True)
def _idm(ego, front, X, V, C, S, TS, L, IS_VEH, lane_x0, speed_limit, p):
    """``IDMVehicle.acceleration`` of row ``ego`` (-1: none, 0) behind ``front`` (-1: free)."""
    if ego < 0 or not IS_VEH[ego]:
        return 0.0
    lane = L[ego]
    target = TS[ego]
    limit = speed_limit[lane]  # index -1: the extra entry, no limit
    if not math.isinf(limit):
        target = _clip(target, 0.0, limit)
    acc = p[CAM] * (1 - (max(V[ego], 0.0) / abs(_not_zero(target, p[EPS]))) ** p[DELTA])
    if front >= 0:
        x0 = lane_x0[lane if lane >= 0 else 0]
        d = (X[front] - x0) - (X[ego] - x0)  # lane_distance_to along the ego's lane
        acc = acc - p[CAM] * (_desired_gap(ego, front, V, C, S, p) / _not_zero(d, p[EPS])) ** 2.0
    return acc


@njit(cache=True)
def substep(n, x, y, heading, speed, target_speed, lane, target_lane, timer, steering,
            acceleration, crashed, impact, has_impact, agents, ext, lane_x0, lane_y,
            lane_width, lane_length, lane_heading, speed_limit, p, dt):
    """One substep: ``IDMVehicle.act`` for the ``n`` background vehicles and
    ``ControlledVehicle.act`` for the ``agents`` (``AGENT`` columns), all on the positions of
    now, then ``Vehicle.step`` for both; the arrays change in place. ``ext`` holds the
    other vehicles the background sees but this does not move (x, y, heading, speed, target
    speed, lane, target lane, controlled, is a vehicle)."""
    ma = agents.shape[0]
    m = ext.shape[0]
    N = n + ma + m
    lanes = lane_x0.shape[0]
    X = np.empty(N)
    Y = np.empty(N)
    V = np.empty(N)
    C = np.empty(N)
    S = np.empty(N)
    TS = np.empty(N)
    L = np.empty(N, dtype=np.int64)
    TL = np.empty(N, dtype=np.int64)
    CTRL = np.empty(N, dtype=np.bool_)
    IS_VEH = np.empty(N, dtype=np.bool_)
    for i in range(n):
        X[i], Y[i], V[i], TS[i] = x[i], y[i], speed[i], target_speed[i]
        C[i], S[i] = np.cos(heading[i]), np.sin(heading[i])
        L[i], TL[i], CTRL[i], IS_VEH[i] = lane[i], target_lane[i], True, True
    for j in range(ma):
        i = n + j
        X[i], Y[i], V[i], TS[i] = agents[j, AX], agents[j, AY], agents[j, AV], agents[j, ATS]
        C[i], S[i] = np.cos(agents[j, AH]), np.sin(agents[j, AH])
        L[i], TL[i] = np.int64(agents[j, AL]), np.int64(agents[j, ATL])
        CTRL[i], IS_VEH[i] = True, True
    for j in range(m):
        i = n + ma + j
        X[i], Y[i], V[i], TS[i] = ext[j, 0], ext[j, 1], ext[j, 3], ext[j, 4]
        C[i], S[i] = np.cos(ext[j, 2]), np.sin(ext[j, 2])
        L[i], TL[i] = np.int64(ext[j, 5]), np.int64(ext[j, 6])
        CTRL[i], IS_VEH[i] = ext[j, 7] > 0, ext[j, 8] > 0
    # StraightLane.on_lane with upstream's margin of 1 m, for every lane and row.
    on = np.zeros((lanes, N), dtype=np.bool_)
    for k in range(lanes):
        for r in range(N):
            s = X[r] - lane_x0[k]
            on[k, r] = (abs(Y[r] - lane_y[k]) <= lane_width[k] / 2 + 1
                        and -p[VEH_LEN] <= s < lane_length[k] + p[VEH_LEN])

    for i in range(n):  # IDMVehicle.act, vehicle after vehicle
        if crashed[i]:
            continue  # returns early: its last action stays
        own_front, own_rear = _neighbours(i, lane[i], X, on, lane_x0)
        if lane[i] != target_lane[i]:
            # change_lane_policy: abort if a controlled vehicle not in my target lane is
            # changing into it within my desired gap ahead (targets of now: TL).
            tgt = target_lane[i]
            x0 = lane_x0[lane[i]]
            for v in range(N):
                if v == i or L[v] == tgt or not CTRL[v] or TL[v] != tgt:
                    continue
                d = (X[v] - x0) - (X[i] - x0)
                if 0 < d < _desired_gap(i, v, V, C, S, p):
                    target_lane[i] = lane[i]
                    TL[i] = lane[i]
                    break
        elif timer[i] > p[DELAY]:
            timer[i] = 0.0
            for step in (-1, 1):  # network.side_lanes order: the later one wins
                c = lane[i] + step
                if c < 0 or c >= lanes:
                    continue
                s = x[i] - lane_x0[c]
                if not (abs(y[i] - lane_y[c]) <= 2 * lane_width[c]
                        and 0 <= s < lane_length[c] + p[VEH_LEN]):
                    continue  # is_reachable_from
                if abs(speed[i]) < 1:
                    continue
                nf, nr = _neighbours(i, c, X, on, lane_x0)
                new_rear_a = _idm(nr, nf, X, V, C, S, TS, L, IS_VEH, lane_x0, speed_limit, p)
                new_rear_pred_a = _idm(nr, i, X, V, C, S, TS, L, IS_VEH, lane_x0,
                                       speed_limit, p)
                if new_rear_pred_a < -p[MAX_BRAKING]:
                    continue
                self_pred_a = _idm(i, nf, X, V, C, S, TS, L, IS_VEH, lane_x0, speed_limit, p)
                self_a = _idm(i, own_front, X, V, C, S, TS, L, IS_VEH, lane_x0, speed_limit, p)
                old_rear_a = _idm(own_rear, i, X, V, C, S, TS, L, IS_VEH, lane_x0,
                                  speed_limit, p)
                old_rear_pred_a = _idm(own_rear, own_front, X, V, C, S, TS, L, IS_VEH,
                                       lane_x0, speed_limit, p)
                jerk = self_pred_a - self_a + p[POLITENESS] * (
                    new_rear_pred_a - new_rear_a + old_rear_pred_a - old_rear_a)
                if jerk < p[MIN_GAIN]:
                    continue
                target_lane[i] = c
                TL[i] = c

        k = target_lane[i]
        steering[i] = _steering(x[i], y[i], heading[i], speed[i], k, p[LENGTH], lane_y,
                                lane_heading, p)
        # IDM on the current lane and, while changing lane, the minimum with the target's.
        acc = _idm(i, own_front, X, V, C, S, TS, L, IS_VEH, lane_x0, speed_limit, p)
        if lane[i] != k:
            tf, _ = _neighbours(i, k, X, on, lane_x0)
            acc = min(acc, _idm(i, tf, X, V, C, S, TS, L, IS_VEH, lane_x0, speed_limit, p))
        acceleration[i] = _clip(acc, -p[ACC_MAX], p[ACC_MAX])

    for j in range(ma):  # ControlledVehicle.act: no follow_road (the lanes outlast it)
        agents[j, ASTEER] = _steering(agents[j, AX], agents[j, AY], agents[j, AH],
                                      agents[j, AV], np.int64(agents[j, ATL]),
                                      agents[j, ALEN], lane_y, lane_heading, p)
        agents[j, AACC] = p[KP_A] * (agents[j, ATS] - agents[j, AV])  # speed_control

    for i in range(n):  # IDMVehicle.step: the timer, then Vehicle.step
        timer[i] = timer[i] + dt
        x[i], y[i], heading[i], speed[i], steering[i], acceleration[i] = _bicycle(
            x[i], y[i], heading[i], speed[i], steering[i], acceleration[i], crashed[i],
            p[MAX_SPEED], p[LENGTH], p, dt)
        if has_impact[i]:
            x[i] = x[i] + impact[i, 0]
            y[i] = y[i] + impact[i, 1]
            crashed[i] = True
            has_impact[i] = False
        lane[i] = _closest_lane(x[i], y[i], heading[i], lane_x0, lane_y, lane_length,
                                lane_heading, p)
    for j in range(ma):
        a = agents[j]
        a[AX], a[AY], a[AH], a[AV], a[ASTEER], a[AACC] = _bicycle(
            a[AX], a[AY], a[AH], a[AV], a[ASTEER], a[AACC], a[ACR] > 0, a[AMAX], a[ALEN], p,
            dt)
        if a[AHI] > 0:
            a[AX] = a[AX] + a[AIX]
            a[AY] = a[AY] + a[AIY]
            a[ACR] = 1.0
            a[AHI] = 0.0
        a[AL] = _closest_lane(a[AX], a[AY], a[AH], lane_x0, lane_y, lane_length, lane_heading,
                              p)
