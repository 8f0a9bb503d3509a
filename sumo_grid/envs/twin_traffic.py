"""Batched IDM/MOBIL background traffic for the highway-env twin: numpy over all vehicles,
and the same model as one compiled loop (``CompiledTraffic``, ``twin_kernel``).

highway-env moves each background vehicle in Python: ``IDMVehicle.act`` (neighbour search,
MOBIL, IDM, steering) and ``Vehicle.step`` (kinematic bicycle) per vehicle per substep, most
of the twin's time. ``BatchedTraffic`` holds the background as arrays and does the same model
once per substep for all of them. It writes what upstream does, in upstream's float
operations where numpy allows, from these upstream files (highway-env 1.12):

- ``highway_env/vehicle/behavior.py``, ``IDMVehicle``: ``acceleration`` and
  ``desired_gap`` (IDM with its class parameters ACC_MAX, COMFORT_ACC_MAX/MIN,
  DISTANCE_WANTED, TIME_WANTED, DELTA), ``change_lane_policy`` (the abort of an ongoing
  change, the LANE_CHANGE_DELAY timer, reachable side lanes, moving vehicles only),
  ``mobil`` (POLITENESS, LANE_CHANGE_MIN_ACC_GAIN, LANE_CHANGE_MAX_BRAKING_IMPOSED), ``act``
  (IDM on the current lane, and the minimum with the target lane while changing) and
  ``step`` (the timer);
- ``highway_env/vehicle/controller.py``, ``ControlledVehicle.steering_control``;
- ``highway_env/vehicle/kinematics.py``, ``Vehicle.step`` and ``clip_actions``;
- ``highway_env/road/road.py``, ``Road.neighbour_vehicles`` (a vehicle is on a lane within
  the lane's half width plus 1 m, the front one is the nearest at or ahead, the rear one the
  nearest strictly behind);
- ``highway_env/road/lane.py``, ``StraightLane.on_lane``, ``is_reachable_from`` and
  ``distance_with_heading`` (closest lane, heading weight 1).

Where the batched model differs from upstream, knowingly (``docs/notes/twin-batched-
traffic.md`` measures that the traffic statistics agree):

- It runs on the lanes it is given, which must be parallel straight lanes along +x
  (what ``twin_network.StraightRoadNetwork`` builds, for any lane count): lane headings
  are constant, so ``steering_control``'s look-ahead heading is the lane's heading, and a lane's
  longitudinal and lateral coordinates are ``x - x0`` and ``y - y0``. ``follow_road`` is
  left out: the twin's lanes outlast every episode (vehicles leave at the route's end).
- Upstream acts one vehicle after another, and one decision reads what earlier vehicles
  decided in the same substep: the abort of a lane change under way looks at the others'
  target lanes. The batch reproduces that order (``_abort``); everything else a vehicle
  decides depends on positions and speeds only, which nothing changes before ``step``.
- Among vehicles at exactly the same longitudinal position on a lane, the neighbour search
  may pick another one than upstream's list order (a tie of floats, measure zero).
- The other vehicles of the road (the agents, and anything a test puts into
  ``road.vehicles``) are seen as leaders and followers by the background, and the
  background is collision-checked against every agent with upstream's own
  ``RoadObject.handle_collisions``; but an upstream vehicle in ``road.vehicles`` that
  searches its own neighbours (an ``IDMVehicle`` a test adds) sees only ``road.vehicles``,
  not the batched background.

``CompiledTraffic`` keeps this class's population and collisions and runs each substep in
``twin_kernel.substep`` instead of ``act``'s and ``step``'s array operations, and moves the
agents' ``MDPVehicle`` objects in the same loop where the road holds only them (the twin's
default, ``traffic="compiled"``; ``docs/results/twin_traffic.md`` has the rates,
``docs/results/twin_traffic_equivalence.md`` the statistics against upstream).
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence

import numpy as np
from highway_env.road.lane import AbstractLane, StraightLane
from highway_env.road.road import Road
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle, MDPVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark

from sumo_grid.envs import twin_kernel

# Upstream's parameters, read from its classes so that a change there carries over.
IDM = IDMVehicle
LENGTH = Vehicle.LENGTH
WIDTH = Vehicle.WIDTH
DIAGONAL = float(np.sqrt(LENGTH ** 2 + WIDTH ** 2))  # RoadObject.diagonal
NOT_ZERO = 1e-2  # utils.not_zero's default eps
HEADING_WEIGHT = 1.0  # StraightLane.distance_with_heading's default


def not_zero(x: np.ndarray, eps: float = NOT_ZERO) -> np.ndarray:
    """``highway_env.utils.not_zero`` over an array."""
    return np.where(np.abs(x) > eps, x, np.where(x >= 0, eps, -eps))


def wrap_to_pi(x: np.ndarray) -> np.ndarray:
    """``highway_env.utils.wrap_to_pi`` over an array."""
    return ((x + np.pi) % (2 * np.pi)) - np.pi


class BatchedTraffic:
    """The background vehicles of one road as arrays, moved by IDM/MOBIL in one batch.

    ``TwinRoad`` calls ``act`` and ``step`` beside its own vehicles (the agents) every
    substep; the environment calls ``sweep``. Each vehicle has a stable integer ``ids``
    entry (its handle in ``background_lanes`` and in placement's ``taken``).
    """

    def __init__(self, lanes: Sequence[AbstractLane],
                 min_gain: float = IDM.LANE_CHANGE_MIN_ACC_GAIN) -> None:
        for lane in lanes:
            if not (isinstance(lane, StraightLane) and lane.direction[0] == 1.0
                    and lane.direction[1] == 0.0):
                raise ValueError(
                    "batched background traffic runs on parallel straight lanes along +x "
                    f"only, got {lane!r}; use traffic='upstream' for this road")
        self.lanes = list(lanes)
        self.lane_x0 = np.array([float(lane.start[0]) for lane in lanes])
        self.lane_y = np.array([float(lane.start[1]) for lane in lanes])
        self.lane_width = np.array([float(lane.width) for lane in lanes])
        self.lane_length = np.array([float(lane.length) for lane in lanes])
        self.lane_heading = np.array([float(lane.heading) for lane in lanes])
        # Index -1 (a vehicle off these lanes) has no speed limit.
        self.speed_limit = np.array([np.inf if lane.speed_limit is None else
                                     float(lane.speed_limit) for lane in lanes] + [np.inf])
        self.min_gain = float(min_gain)
        """MOBIL's least acceleration gain (m/s^2) for a lane change (upstream's class
        constant unless a lane-change profile sets it, ``scenario.lane_changes``)."""
        self.clear()

    # --- the population ----------------------------------------------------------------

    def clear(self) -> None:
        """Remove every vehicle (ids count from 0 again, so that a seeded reset repeats
        them too)."""
        self._next_id = 0
        self.ids = np.zeros(0, dtype=np.int64)
        self.x = np.zeros(0)
        self.y = np.zeros(0)
        self.heading = np.zeros(0)
        self.speed = np.zeros(0)
        self.target_speed = np.zeros(0)
        self.lane = np.zeros(0, dtype=np.int64)
        self.target_lane = np.zeros(0, dtype=np.int64)
        self.timer = np.zeros(0)
        self.steering = np.zeros(0)
        self.acceleration = np.zeros(0)
        self.crashed = np.zeros(0, dtype=bool)
        self.impact = np.zeros((0, 2))
        self.has_impact = np.zeros(0, dtype=bool)

    def __len__(self) -> int:
        return len(self.x)

    def add(self, lane: np.ndarray, s: np.ndarray, speed: np.ndarray,
            target_speed: np.ndarray) -> np.ndarray:
        """Add vehicles centred at ``s`` on lanes ``lane`` (indices into the lanes given),
        heading along the lane; return their ids. The state is what ``IDMVehicle(road,
        lane.position(s, 0), heading=0, speed, target_speed=...)`` starts with."""
        lane = np.asarray(lane, dtype=np.int64)
        n = len(lane)
        x = self.lane_x0[lane] + np.asarray(s, dtype=float)
        y = self.lane_y[lane].copy()
        heading = np.zeros(n)
        speed = np.asarray(speed, dtype=float)
        # ControlledVehicle: ``target_speed or speed``.
        target = np.asarray(target_speed, dtype=float)
        target = np.where(target != 0, target, speed)
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        closest = self.closest_lane(x, y, heading)
        # IDMVehicle.__init__: timer = (sum(position) * pi) % LANE_CHANGE_DELAY.
        timer = ((x + y) * np.pi) % IDM.LANE_CHANGE_DELAY
        self.ids = np.concatenate([self.ids, ids])
        self.x = np.concatenate([self.x, x])
        self.y = np.concatenate([self.y, y])
        self.heading = np.concatenate([self.heading, heading])
        self.speed = np.concatenate([self.speed, speed])
        self.target_speed = np.concatenate([self.target_speed, target])
        self.lane = np.concatenate([self.lane, closest])
        self.target_lane = np.concatenate([self.target_lane, closest])
        self.timer = np.concatenate([self.timer, timer])
        self.steering = np.concatenate([self.steering, np.zeros(n)])
        self.acceleration = np.concatenate([self.acceleration, np.zeros(n)])
        self.crashed = np.concatenate([self.crashed, np.zeros(n, dtype=bool)])
        self.impact = np.concatenate([self.impact, np.zeros((n, 2))])
        self.has_impact = np.concatenate([self.has_impact, np.zeros(n, dtype=bool)])
        return ids

    def keep(self, mask: np.ndarray) -> None:
        """Keep only the vehicles where ``mask`` is true."""
        for name in ("ids", "x", "y", "heading", "speed", "target_speed", "lane",
                     "target_lane", "timer", "steering", "acceleration", "crashed",
                     "impact", "has_impact"):
            setattr(self, name, getattr(self, name)[mask])

    def remove(self, ids: Sequence[Hashable]) -> None:
        """Remove the vehicles with these ids."""
        self.keep(~np.isin(self.ids, np.asarray(list(ids), dtype=np.int64)))

    def sweep(self, end: float) -> None:
        """Remove crashed vehicles and those whose front passed ``end`` (the route's end)."""
        gone = self.crashed | (self.x + LENGTH / 2 >= end)
        if gone.any():
            self.keep(~gone)

    def kinematics(self) -> np.ndarray:
        """(n, 4) rows of (x, y, vx, vy), as ``Vehicle.velocity`` = speed * direction."""
        return np.stack([self.x, self.y, self.speed * np.cos(self.heading),
                         self.speed * np.sin(self.heading)], axis=1)

    # --- one substep -------------------------------------------------------------------

    def act(self, road: Road) -> None:
        """Decide every vehicle's steering and acceleration on the positions of now
        (``IDMVehicle.act`` for all), seeing the other vehicles of ``road`` too.

        One neighbour search answers every query of the substep (each vehicle's own lane,
        the target lane of a change under way, MOBIL's candidate lanes), and two IDM
        evaluations cover MOBIL's six accelerations and the final command.
        """
        n = len(self)
        if not n:
            return
        m = Scene(self, road)
        me = np.arange(n)
        live = ~self.crashed
        # IDMVehicle.change_lane_policy: a change under way may be aborted; otherwise, once
        # the timer passes LANE_CHANGE_DELAY, MOBIL looks at each reachable side lane.
        ongoing = np.flatnonzero(live & (self.lane != self.target_lane))
        due = np.flatnonzero(live & (self.lane == self.target_lane)
                             & (self.timer > IDM.LANE_CHANGE_DELAY))
        cand_who, cand_lane, cand_side = self._candidates(due)
        who = np.concatenate([me, ongoing, cand_who])
        lanes = np.concatenate([self.lane, self.target_lane[ongoing], cand_lane])
        front, rear = m.neighbours(who, lanes)
        own_front, own_rear = front[:n], rear[:n]
        k = n + ongoing.size
        ongoing_front, cand_front, cand_rear = front[n:k], front[k:], rear[k:]

        before = self.target_lane.copy()
        self.timer[due] = 0.0
        target_front = np.full(n, -1, dtype=np.int64)
        changing = np.zeros(0, dtype=np.int64)
        if cand_who.size:
            go = m.mobil(cand_who, cand_front, cand_rear, own_front[cand_who],
                         own_rear[cand_who])
            for side in (-1, 1):  # network.side_lanes order: the later one wins
                pick = go & (cand_side == side)
                self.target_lane[cand_who[pick]] = cand_lane[pick]
                target_front[cand_who[pick]] = cand_front[pick]
            changing = np.unique(cand_who[go])
        if ongoing.size:
            abort = self._abort(m, ongoing, before)
            self.target_lane[ongoing[abort]] = self.lane[ongoing[abort]]
            ongoing, ongoing_front = ongoing[~abort], ongoing_front[~abort]
            target_front[ongoing] = ongoing_front
            changing = np.union1d(changing, ongoing)

        self.steering = self._steering_control()
        # IDM on the current lane and, while changing lane, the minimum with the target's.
        acc = m.idm(np.concatenate([me, changing]),
                    np.concatenate([own_front, target_front[changing]]))
        acc, on_target = acc[:n], acc[n:]
        acc[changing] = np.minimum(acc[changing], on_target)
        acc = np.minimum(np.maximum(acc, -IDM.ACC_MAX), IDM.ACC_MAX)
        # IDMVehicle.act returns early for a crashed vehicle (its last action stays).
        self.acceleration = np.where(self.crashed, self.acceleration, acc)

    def _candidates(self, due: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(vehicle, side lane, side) pairs MOBIL must judge: each side lane of a vehicle in
        ``due`` that exists and ``is_reachable_from`` its position, if it is moving."""
        lanes = len(self.lanes)
        moving = np.abs(self.speed[due]) >= 1
        who, lane, side = [], [], []
        for step in (-1, 1):
            cand = self.lane[due] + step
            k = np.clip(cand, 0, lanes - 1)
            s = self.x[due] - self.lane_x0[k]
            ok = moving & (cand >= 0) & (cand < lanes) & (
                np.abs(self.y[due] - self.lane_y[k]) <= 2 * self.lane_width[k]) & (
                s >= 0) & (s < self.lane_length[k] + AbstractLane.VEHICLE_LENGTH)
            who.append(due[ok])
            lane.append(cand[ok])
            side.append(np.full(int(ok.sum()), step))
        return (np.concatenate(who), np.concatenate(lane).astype(np.int64),
                np.concatenate(side))

    def _abort(self, m: Scene, ongoing: np.ndarray, before: np.ndarray) -> np.ndarray:
        """Which changes under way to abort: a controlled vehicle not yet in my target lane
        is changing into it within my desired gap ahead (``change_lane_policy``).

        Upstream decides vehicle after vehicle, so a vehicle sees the targets that the
        background vehicles before it in the list set in this substep (MOBIL's new
        targets, already in ``self.target_lane``, and earlier aborts) and the others'
        targets of before (``before``). An abort only depends on earlier ones, so
        repeating the vectorised check until nothing changes gives upstream's sequence
        (once, unless aborts chain).
        """
        n = len(self)
        k = ongoing.size
        tgt = before[ongoing][:, None]
        cols = np.arange(len(m.x))
        x0 = self.lane_x0[self.lane[ongoing]][:, None]
        d = (m.x[None, :] - x0) - (self.x[ongoing][:, None] - x0)
        close = (d > 0) & (d < m.desired_gap(ongoing[:, None], cols[None, :]))
        close &= m.controlled[None, :] & (m.lane[None, :] != tgt)
        close[np.arange(k), ongoing] = False  # not myself
        earlier = cols[None, :] < ongoing[:, None]  # background rows before me in the list
        old = m.target_lane.copy()
        old[:n] = before
        abort = np.zeros(k, dtype=bool)
        for _ in range(k + 1):
            now = old.copy()
            now[:n] = self.target_lane
            now[ongoing[abort]] = self.lane[ongoing[abort]]
            seen = np.where(earlier, now[None, :], old[None, :])
            again = (close & (seen == tgt)).any(axis=1)
            if np.array_equal(again, abort):
                break
            abort = again
        return abort

    def _steering_control(self) -> np.ndarray:
        """``ControlledVehicle.steering_control`` towards the target lane, clipped as
        ``IDMVehicle.act`` clips it."""
        k = self.target_lane
        lateral = self.y - self.lane_y[k]
        speed = not_zero(self.speed)
        lateral_speed_command = -ControlledVehicle.KP_LATERAL * lateral
        heading_command = np.arcsin(np.clip(lateral_speed_command / speed, -1, 1))
        heading_ref = self.lane_heading[k] + np.clip(heading_command, -np.pi / 4, np.pi / 4)
        heading_rate_command = ControlledVehicle.KP_HEADING * wrap_to_pi(
            heading_ref - self.heading)
        slip_angle = np.arcsin(np.clip(LENGTH / 2 / speed * heading_rate_command, -1, 1))
        steering = np.arctan(2 * np.tan(slip_angle))
        limit = ControlledVehicle.MAX_STEERING_ANGLE
        return np.clip(np.clip(steering, -limit, limit), -limit, limit)

    def step(self, dt: float) -> None:
        """``IDMVehicle.step`` for all: the timer, then ``Vehicle.step``'s bicycle model."""
        if not len(self):
            return
        self.timer = self.timer + dt
        # Vehicle.clip_actions
        steering = np.where(self.crashed, 0.0, self.steering)
        acc = np.where(self.crashed, -1.0 * self.speed, self.acceleration)
        acc = np.where(self.speed > Vehicle.MAX_SPEED,
                       np.minimum(acc, 1.0 * (Vehicle.MAX_SPEED - self.speed)),
                       np.where(self.speed < Vehicle.MIN_SPEED,
                                np.maximum(acc, 1.0 * (Vehicle.MIN_SPEED - self.speed)), acc))
        self.steering, self.acceleration = steering, acc
        beta = np.arctan(1 / 2 * np.tan(steering))
        self.x = self.x + self.speed * np.cos(self.heading + beta) * dt
        self.y = self.y + self.speed * np.sin(self.heading + beta) * dt
        if self.has_impact.any():
            self.x = self.x + np.where(self.has_impact, self.impact[:, 0], 0.0)
            self.y = self.y + np.where(self.has_impact, self.impact[:, 1], 0.0)
            self.crashed = self.crashed | self.has_impact
            self.has_impact = np.zeros(len(self), dtype=bool)
        self.heading = self.heading + self.speed * np.sin(beta) / (LENGTH / 2) * dt
        self.speed = self.speed + acc * dt
        self.lane = self.closest_lane(self.x, self.y, self.heading)

    def closest_lane(self, x: np.ndarray, y: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """``RoadNetwork.get_closest_lane_index`` (argmin of ``distance_with_heading``)."""
        s = x[:, None] - self.lane_x0[None, :]
        d = (np.abs(y[:, None] - self.lane_y[None, :]) + np.maximum(s - self.lane_length, 0)
             + np.maximum(0 - s, 0)
             + HEADING_WEIGHT * np.abs(wrap_to_pi(heading[:, None] - self.lane_heading)))
        return np.argmin(d, axis=1)

    def collide(self, checkers: Sequence[Vehicle], dt: float) -> None:
        """Collisions between each vehicle of ``checkers`` (the agents) and the background,
        by upstream's own ``handle_collisions`` on a stand-in ``Vehicle`` for each pair that
        passes a vectorised pre-filter looser than upstream's spherical pre-check."""
        if not len(self) or not checkers:
            return
        pos = np.array([v.position for v in checkers], dtype=float).reshape(-1, 2)
        reach = np.array([v.diagonal / 2 + abs(v.speed) * dt for v in checkers])
        dist = np.hypot(self.x[None, :] - pos[:, :1], self.y[None, :] - pos[:, 1:])
        near = dist <= reach[:, None] + DIAGONAL / 2 + 1e-6
        if not near.any():
            return
        for a, j in zip(*np.nonzero(near), strict=True):  # the few pairs within reach
            other = Vehicle(None, [self.x[j], self.y[j]], float(self.heading[j]),
                            float(self.speed[j]))
            other.check_collisions = False
            checkers[a].handle_collisions(other, dt)
            if other.impact is not None:
                self.impact[j] = other.impact
                self.has_impact[j] = True
            self.crashed[j] |= other.crashed



def other_rows(traffic: BatchedTraffic, road: Road, skip: int = 0) -> np.ndarray:
    """(m, 9) rows of the road's other vehicles (``road.vehicles`` but the first ``skip``,
    and ``road.objects`` but landmarks, in that order) as the background sees them: x, y,
    heading, speed, target speed, lane and target lane (indices into ``traffic.lanes``; -1
    off them, -2 no target lane), controlled, is a vehicle."""
    others = [v for v in road.vehicles[skip:] + road.objects if not isinstance(v, Landmark)]
    lanes = {id(lane): k for k, lane in enumerate(traffic.lanes)}

    def lane_of(index: object) -> int:  # -1: not one of the batched lanes
        try:
            return lanes.get(id(road.network.get_lane(index)), -1)
        except (KeyError, IndexError, TypeError, ValueError):
            return -1

    # One row per other vehicle (the agents: a handful), not per background vehicle.
    rows = [(float(v.position[0]), float(v.position[1]), float(v.heading),
             float(v.speed), float(getattr(v, "target_speed", 0) or 0),
             lane_of(getattr(v, "lane_index", None)),
             lane_of(v.target_lane_index) if isinstance(v, ControlledVehicle) else -2,
             isinstance(v, ControlledVehicle), isinstance(v, Vehicle))
            for v in others]
    return np.array(rows, dtype=float).reshape(-1, 9)


class Scene:
    """Everything the background sees in one substep, on positions frozen for the substep:
    the batched vehicles (rows ``0..n-1``, in ``traffic``'s order) and then the road's
    other vehicles (``road.vehicles`` and ``road.objects`` but landmarks, in that order).

    Its methods are upstream's decisions over arrays of rows (``-1``: no vehicle), public so
    that tests hold them against upstream's ``IDMVehicle`` for the same states.
    """

    def __init__(self, traffic: BatchedTraffic, road: Road) -> None:
        t = self.t = traffic
        ext = other_rows(t, road)
        self.x = np.concatenate([t.x, ext[:, 0]])
        self.y = np.concatenate([t.y, ext[:, 1]])
        heading = np.concatenate([t.heading, ext[:, 2]])
        self.speed = np.concatenate([t.speed, ext[:, 3]])
        self.target_speed = np.concatenate([t.target_speed, ext[:, 4]])
        self.lane = np.concatenate([t.lane, ext[:, 5].astype(np.int64)])
        self.target_lane = np.concatenate([t.target_lane, ext[:, 6].astype(np.int64)])
        self.controlled = np.concatenate([np.ones(len(t), dtype=bool), ext[:, 7] > 0])
        # IDMVehicle.acceleration returns 0 for an ego that is not a Vehicle (an obstacle).
        self.is_vehicle = np.concatenate([np.ones(len(t), dtype=bool), ext[:, 8] > 0])
        self.cos, self.sin = np.cos(heading), np.sin(heading)
        # Road.neighbour_vehicles: who is on each lane (StraightLane.on_lane, margin 1 m),
        # sorted by longitudinal position.
        self.on_lane: list[tuple[np.ndarray, np.ndarray]] = []
        for k in range(len(t.lanes)):
            s = self.x - t.lane_x0[k]
            on = ((np.abs(self.y - t.lane_y[k]) <= t.lane_width[k] / 2 + 1)
                  & (s >= -AbstractLane.VEHICLE_LENGTH)
                  & (s < t.lane_length[k] + AbstractLane.VEHICLE_LENGTH))
            idx = np.flatnonzero(on)
            order = np.argsort(s[idx], kind="stable")
            self.on_lane.append((s[idx][order], idx[order]))

    def neighbours(self, who: np.ndarray, lane: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Preceding and following mover (row, -1 for none) of each ``who`` on ``lane``."""
        front = np.full(len(who), -1, dtype=np.int64)
        rear = np.full(len(who), -1, dtype=np.int64)
        for k, (svals, idx) in enumerate(self.on_lane):
            sel = np.flatnonzero(lane == k)
            if not sel.size or not idx.size:
                continue
            rows = who[sel]
            s = self.x[rows] - self.t.lane_x0[k]
            p = np.searchsorted(svals, s, side="left")
            behind = p > 0
            rear[sel[behind]] = idx[p[behind] - 1]
            p = p + ((p < idx.size) & (idx[np.minimum(p, idx.size - 1)] == rows))  # not me
            ahead = p < idx.size
            front[sel[ahead]] = idx[p[ahead]]
        return front, rear

    def desired_gap(self, ego: np.ndarray, front: np.ndarray) -> np.ndarray:
        """``IDMVehicle.desired_gap`` (projected) of rows ``ego`` behind rows ``front``."""
        ab = -IDM.COMFORT_ACC_MAX * IDM.COMFORT_ACC_MIN
        v = self.speed[ego]
        c, s = self.cos[ego], self.sin[ego]
        dv = (v * c - self.speed[front] * self.cos[front]) * c + (
            v * s - self.speed[front] * self.sin[front]) * s
        return IDM.DISTANCE_WANTED + v * IDM.TIME_WANTED + v * dv / (2 * np.sqrt(ab))

    def idm(self, ego: np.ndarray, front: np.ndarray) -> np.ndarray:
        """``IDMVehicle.acceleration`` of rows ``ego`` (-1: none, 0) behind rows ``front``
        (-1: a free road)."""
        valid = ego >= 0
        e = np.where(valid, ego, 0)
        valid &= self.is_vehicle[e]
        lane = self.lane[e]
        target = np.clip(self.target_speed[e], 0, self.t.speed_limit[lane])
        target = np.where(np.isinf(self.t.speed_limit[lane]), self.target_speed[e], target)
        acc = IDM.COMFORT_ACC_MAX * (1 - np.power(
            np.maximum(self.speed[e], 0) / np.abs(not_zero(target)), IDM.DELTA))
        has_front = valid & (front >= 0)
        f = np.where(has_front, front, 0)
        x0 = self.t.lane_x0[np.where(lane >= 0, lane, 0)]
        d = (self.x[f] - x0) - (self.x[e] - x0)  # lane_distance_to along the ego's lane
        gap = self.desired_gap(e, f)
        acc = np.where(has_front,
                       acc - IDM.COMFORT_ACC_MAX * np.power(gap / not_zero(d), 2), acc)
        return np.where(valid, acc, 0.0)

    def mobil(self, who: np.ndarray, new_front: np.ndarray, new_rear: np.ndarray,
              old_front: np.ndarray, old_rear: np.ndarray) -> np.ndarray:
        """``IDMVehicle.mobil`` of rows ``who`` towards a side lane where their neighbours
        would be ``new_front``/``new_rear`` (no route: the background's case);
        ``old_front``/``old_rear`` are their neighbours on their own lane."""
        k = who.size
        acc = self.idm(np.concatenate([new_rear, new_rear, who, who, old_rear, old_rear]),
                       np.concatenate([new_front, who, new_front, old_front, who, old_front]))
        new_rear_a, new_rear_pred_a, self_pred_a, self_a, old_rear_a, old_rear_pred_a = (
            acc.reshape(6, k))
        safe = ~(new_rear_pred_a < -IDM.LANE_CHANGE_MAX_BRAKING_IMPOSED)
        jerk = self_pred_a - self_a + IDM.POLITENESS * (
            new_rear_pred_a - new_rear_a + old_rear_pred_a - old_rear_a)
        return safe & ~(jerk < self.t.min_gain)


def kernel_params() -> np.ndarray:
    """Upstream's class constants in ``twin_kernel.PARAMS`` order."""
    values = {"LENGTH": LENGTH, "MAX_SPEED": Vehicle.MAX_SPEED, "MIN_SPEED": Vehicle.MIN_SPEED,
              "VEHICLE_LENGTH": AbstractLane.VEHICLE_LENGTH, "NOT_ZERO": NOT_ZERO,
              "HEADING_WEIGHT": HEADING_WEIGHT,
              "KP_LATERAL": ControlledVehicle.KP_LATERAL,
              "KP_HEADING": ControlledVehicle.KP_HEADING,
              "MAX_STEERING_ANGLE": ControlledVehicle.MAX_STEERING_ANGLE}
    return np.array([float(values[k]) if k in values else float(getattr(IDM, k))
                     for k in twin_kernel.PARAMS])


class CompiledTraffic(BatchedTraffic):
    """``BatchedTraffic`` whose substep is one compiled loop, ``twin_kernel.substep``: the
    same model, population handling and collisions, and, where it can, the agents' own
    ``MDPVehicle`` control and motion in the same loop.

    ``act`` freezes what the background sees of the road's other vehicles (upstream's
    order: the background decides on the agents' state of before the substep) and says
    whether it takes the agents too; ``step`` decides and moves, and writes the agents'
    new state back into their ``MDPVehicle`` objects.
    """

    def __init__(self, lanes: Sequence[AbstractLane],
                 min_gain: float = IDM.LANE_CHANGE_MIN_ACC_GAIN) -> None:
        super().__init__(lanes, min_gain)
        self._params = kernel_params()
        self._params[twin_kernel.PARAMS.index("LANE_CHANGE_MIN_ACC_GAIN")] = self.min_gain
        self._ext: np.ndarray | None = None
        self._agents: list[MDPVehicle] = []
        self._state = np.zeros((0, len(twin_kernel.AGENT)))
        self._lane_ids = {id(lane): k for k, lane in enumerate(self.lanes)}

    def act(self, road: Road) -> bool:
        """Freeze the road's other vehicles for this substep; return whether ``step`` moves
        them too (all of ``road.vehicles`` are plain ``MDPVehicle`` agents on these lanes,
        before their lanes' end, and the road keeps no history), else they act and step
        themselves, upstream's way."""
        self._state = self._agent_rows(road)
        self._agents = list(road.vehicles) if self._state is not None else []
        if self._state is None:
            self._state = np.zeros((0, len(twin_kernel.AGENT)))
            self._ext = other_rows(self, road)
        else:
            self._ext = other_rows(self, road, skip=len(road.vehicles))
        return bool(self._agents)

    def _agent_rows(self, road: Road) -> np.ndarray | None:
        """The agents' ``twin_kernel.AGENT`` rows, or ``None`` if the kernel cannot move
        every vehicle of ``road.vehicles`` as upstream would."""
        if road.record_history:
            return None
        rows = []
        for v in road.vehicles:
            if type(v) is not MDPVehicle:
                return None
            lane = self._lane_ids.get(id(v.lane), -1)
            target = self._lane_ids.get(id(road.network.get_lane(v.target_lane_index)), -1)
            if lane < 0 or target < 0:
                return None
            x, y = float(v.position[0]), float(v.position[1])
            if (x - self.lane_x0[target]
                    > self.lane_length[target] - AbstractLane.VEHICLE_LENGTH / 2):
                return None  # follow_road would switch lanes here
            impact = (0.0, 0.0, 0.0) if v.impact is None else (*map(float, v.impact), 1.0)
            rows.append((x, y, float(v.heading), float(v.speed), float(v.target_speed),
                         target, lane, float(v.crashed), *impact, float(v.LENGTH),
                         float(v.MAX_SPEED), 0.0, 0.0))
        return np.array(rows, dtype=float).reshape(-1, len(twin_kernel.AGENT))

    def step(self, dt: float) -> None:
        """Decide (``IDMVehicle.act``) and move (``IDMVehicle.step``) every background
        vehicle, and the agents ``act`` took (``ControlledVehicle.act`` and ``Vehicle.step``)."""
        ext, self._ext = self._ext, None
        agents, self._agents = self._agents, []
        if ext is None:
            raise RuntimeError("CompiledTraffic.step before act: the substep needs the "
                               "road's other vehicles as they were before they acted")
        state = self._state
        twin_kernel.substep(len(self), self.x, self.y, self.heading, self.speed,
                            self.target_speed, self.lane, self.target_lane, self.timer,
                            self.steering, self.acceleration, self.crashed, self.impact,
                            self.has_impact, state, ext, self.lane_x0, self.lane_y,
                            self.lane_width, self.lane_length, self.lane_heading,
                            self.speed_limit, self._params, float(dt))
        a = twin_kernel
        for v, row in zip(agents, state.tolist(), strict=True):
            v.position[0], v.position[1] = row[a.AX], row[a.AY]
            v.heading, v.speed = row[a.AH], row[a.AV]
            v.action = {"steering": row[a.ASTEER], "acceleration": row[a.AACC]}
            if v.impact is not None:  # Vehicle.step: the impact moved it, it crashed
                v.crashed, v.impact = True, None
            k = int(row[a.AL])
            v.lane_index = (*v.lane_index[:2], k)
            v.lane = self.lanes[k]

__all__ = ["BatchedTraffic", "CompiledTraffic", "Scene", "kernel_params", "not_zero",
           "other_rows", "wrap_to_pi"]
