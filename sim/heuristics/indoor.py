"""The indoor heuristic: the hallway, the rooms whose beacon lights, home along the breadcrumbs.

Drive the hallway, centred, away from the exit; at an opening on a side where a target is lit,
turn towards it until the beacon flips and go in only if that bearing points through the
opening; once the target is visited, back along the breadcrumbs to the hallway; turn back at the
hallway's end; at the same dead end a second time with targets still missing, follow walls
through the rooms to get round it (debris can close the hallway; side doors between rooms keep
the floor solvable); home along the breadcrumbs after all five. With ``goal_mode="vector"`` the
same routine, the goal's bearing read from the vector.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

from sim.heuristics.angles import dir_index, wrap
from sim.heuristics.base import ReactiveBaseline
from sim.sensors import GOAL_VECTOR_SCALE_M


class HallwayBypass:
    """Getting round a hallway that debris has closed: follow walls through the rooms.

    Part of ``ReactiveRoomSearch`` (its state: ``_explore_dir``, ``_reversals``, ``_resume``,
    ``_bypass``, ``_bypassed``, ``_dead_ends``, ``state``), kept apart because it is its own
    manoeuvre with its own patience and exits.
    """

    def _start_bypass(self) -> bool:
        """At a dead end with targets still missing: try to get round it through the rooms.

        Debris can close the hallway; the floor stays solvable through doors between rooms, so
        the rover follows walls (left-hand rule, then right-hand) until it comes out beyond the
        dead end, for a limited time: the second time it reaches that dead end (the first time it
        sweeps the hallway back, in case a door was missed), not at the exit end, once per dead end.
        """
        x, y = self.odo.x, self.odo.y
        done = self.tracker.visited.all() if self.decoder.beacons is not None else self.vector_visits >= self.num_targets
        if done or math.hypot(x, y) < 6.0:
            return False
        if any(math.hypot(px - x, py - y) < 4.0 for px, py in self._bypassed):
            return False
        if not any(math.hypot(px - x, py - y) < 4.0 for px, py in self._dead_ends):
            self._dead_ends.append((x, y))  # first time here: sweep the hallway back first
            return False
        self._bypassed.append((x, y))
        d = self._explore_dir
        goal = (x + 8.0 * math.cos(d), y + 8.0 * math.sin(d))
        self._bypass = {"goal": goal, "end": (x, y), "since": self.t, "dir": d}
        self.state = "bypass"
        self._goal_key = None
        return True

    def _do_bypass(self) -> tuple[float, float] | None:
        b = self._bypass
        x, y = self.odo.x, self.odo.y
        ex, ey = b["end"]
        beyond = (x - ex) * math.cos(b["dir"]) + (y - ey) * math.sin(b["dir"])
        aside = -(x - ex) * math.sin(b["dir"]) + (y - ey) * math.cos(b["dir"])
        if beyond > 1.5 and abs(aside) < 1.0:  # back on the hallway's line beyond the dead end: explore on
            self.state, self._bypass = "explore", None
            return None
        if self.t - b["since"] > self.bypass_patience_s:  # no way round: back to the dead end, turn back
            self._explore_dir = wrap(b["dir"] + math.pi)
            self._reversals += 1
            self._resume = b["end"]
            self.state, self._bypass = "exit", None
            return None
        tr = self.tracker
        lit = [i for i in range(tr.n) if tr.lit[i] and not tr.visited[i]]
        if lit:  # a target lit beside the walls being followed: step in towards it (if open) for a while
            i = lit[0]
            if b.get("target") != i or self.t > b["step_until"] + 6.0:
                d = self.heading + tr.side[i] * math.radians(80.0)
                open_ = self.roomy[dir_index(d)] >= 2.0
                b["target"], b["step_until"] = i, self.t + (8.0 if open_ else 0.0)
                b["step"] = (x + 2.5 * math.cos(d), y + 2.5 * math.sin(d))
            if self.t < b["step_until"]:
                return self.navigate(b["step"], speed=0.5, key=("bypass-step", i, b["step"]), bug=False)
        side = 1.0 if self.t - b["since"] < 0.5 * self.bypass_patience_s else -1.0
        return self.wall_follow(side)


class VectorHallway:
    """The hallway routine of ``ReactiveRoomSearch`` for goal-vector layouts (no beacons to scan)."""

    def _decide_vector(self) -> tuple[float, float]:
        """Goal-vector layouts: the same hallway routine, with the goal's bearing given by the sensor.

        The vector points at the nearest unvisited room's centre (then home): drive the hallway
        towards it; at an opening on its side whose direction is within ``match_rad`` of its
        bearing, go in; when the goal jumps (that room is done, or another is now nearer) go back
        to the hallway; at a dead end, the bypass as with beacons.
        """
        x, y = self.odo.x, self.odo.y
        gx, gy = self.goal_point
        axis = self.home_heading
        along = (gx - x) * math.cos(axis) + (gy - y) * math.sin(axis)
        lateral = -(gx - x) * math.sin(axis) + (gy - y) * math.cos(axis)
        if self.vector_jump and self.state == "enter":
            self.state = "exit"
        if self.state == "bypass":
            out = self._do_bypass()
            if out is not None:
                return out
        if self.state == "enter":
            sx, sy = self._resume
            through = (x - sx) * math.cos(self._enter_dir) + (y - sy) * math.sin(self._enter_dir)
            if (self.t - self._enter_since > 8.0 and through < 1.5) or self.t - self._enter_since > 40.0:
                self._rejected.append((sx, sy, 0.0))
                self.state = "exit"
            else:
                return self.navigate((gx, gy), speed=0.6, key=("enter-vector", self._resume))
        if self.state == "exit":
            if self._exit_since is None:
                self._exit_since = self.t
            near = 0.8 if self.t - self._exit_since < 20.0 else 2.0
            if math.hypot(self._resume[0] - x, self._resume[1] - y) >= near:
                return self.navigate(self._trail_goal(self._resume), key=("exit", self._resume), bug=False)
            self._exit_since = None
        self.state = "explore"
        # which way along the hallway: towards the goal (home at the end, which lies on the hallway)
        if abs(along) > 5.0:  # well past it (rooms are ~10 m wide: its door is within about 4 m of it)
            want = axis if along > 0.0 else wrap(axis + math.pi)
            if abs(wrap(want - self._explore_dir)) > 0.5 * math.pi:
                self._explore_dir = want  # (not a dead end: the ordinary arc turn will do)
                self._reversals += 1
        aligned = abs(wrap(self.heading - self._explore_dir)) < math.radians(25.0) and self._in_hallway()
        for side in (1.0, -1.0):
            if aligned:
                self._side_dists[side].append(float(self.free[dir_index(self._explore_dir + side * 0.5 * math.pi)]))
            else:
                self._side_dists[side].clear()
        # the goal's side of the hallway, relative to the way it is being driven
        goal_side = (1.0 if lateral > 0.0 else -1.0) * (1.0 if abs(wrap(self._explore_dir - axis)) < 0.5 * math.pi else -1.0)
        if aligned and abs(lateral) > 2.5:  # the goal is in a room on that side: its door?
            o = self._opening(goal_side)
            bearing = math.atan2(gy - y, gx - x)
            if o is not None and abs(wrap(bearing - o)) < self.match_rad and not any(
                    ps in (goal_side, 0.0) and math.hypot(px - x, py - y) < 1.5 for px, py, ps in self._rejected):
                self._resume = (x, y)
                self._enter_dir = o
                self._enter_since = self.t
                self.state = "enter"
                return self.navigate((gx, gy), speed=0.6, key=("enter-vector", self._resume))
        if abs(lateral) <= 2.5 and math.hypot(gx - x, gy - y) < 3.0:  # on the hallway and close: go there
            return self.navigate((gx, gy), speed=0.6, key=("vector-goal", round(gx), round(gy)))
        across = max(float(self.free[dir_index(self._explore_dir + math.radians(a))]) for a in range(-35, 40, 5))
        if abs(wrap(self._explore_dir - self.heading)) < math.radians(30.0) and across < 2.2 \
                and float(self.ranges[0]) < 2.8:
            if self._start_bypass():
                return self._do_bypass()
        speed = self.seek_speed if math.hypot(gx - x, gy - y) < GOAL_VECTOR_SCALE_M else self.cruise_speed
        return self.navigate_dir(self._explore_dir, ("explore", self._reversals), speed=speed,
                                 window=math.radians(60.0), centre=True)


class ReactiveRoomSearch(VectorHallway, HallwayBypass, ReactiveBaseline):
    """Indoor: down the hallway, into rooms whose beacon lights, back out, home along the breadcrumbs.

    Beacons light through walls and a 5 m beacon spans more than one door, so lit targets are
    looked for from the hallway (every room opens onto it): at each opening on a side where a
    target is lit, the rover turns towards that side until the beacon flips, which gives the
    target's bearing, and goes in only if that bearing points into the opening. After the room
    it goes back along its breadcrumbs to where it left the hallway. At a dead end it turns back;
    reaching the same dead end again with targets still missing, it tries to get round it
    through the rooms (``_start_bypass``). Home: the breadcrumbs, then the hallway to its end wall
    (``_home_indoor``), a landmark that odometry drift does not move.

    Reads: the observation (LIDAR sectors or rays, compass, the five beacon pairs or the goal
    vector, hazard) and its own odometry, free-space map, breadcrumbs and beacon history.
    """

    scenario = "indoor"
    cruise_speed = 0.8
    seek_speed = 0.65  # along the hallway while a target is lit (doors are looked for)
    hazard_warn = 0.97  # corridor fires hug a wall: keeping to the middle beats dodging (see _hazard_reflex)
    opening_m = 2.5  # free this far sideways through the wall line: a doorway
    match_rad = math.radians(35.0)  # bearing within this of the opening: the target is through it
    enter_patience_s = 25.0
    home_wall_m = 5.0  # this close to the odometry origin, home is the hallway's end wall
    bypass_patience_s = 100.0

    def _reset_scenario(self) -> None:
        self._explore_dir: float | None = None
        self._reversals = 0
        self._resume: tuple[float, float] | None = None  # hallway point to come back to after a room
        self._target: int | None = None
        self._rejected: list[tuple[float, float, float]] = []  # (x, y, side) openings that were not it
        self._scan: dict[str, Any] | None = None
        self._enter_dir = 0.0
        self._enter_since = 0.0
        n = int(round(4.0 / self.dt))
        self._side_dists: dict[float, deque[float]] = {1.0: deque(maxlen=n), -1.0: deque(maxlen=n)}
        self._bypass: dict[str, Any] | None = None
        self._exit_since: float | None = None
        self._bypassed: list[tuple[float, float]] = []  # dead ends already tried
        self._dead_ends: list[tuple[float, float]] = []  # dead ends turned back at
        self._wall_home: float | None = None  # when the drive to the hallway's end wall began
        self.state = "explore"

    def _decide(self) -> tuple[float, float]:
        if self._explore_dir is None:
            self._explore_dir = self.home_heading
        if self.decoder.beacons is None:
            return self._decide_vector()
        tr = self.tracker
        x, y = self.odo.x, self.odo.y
        if tr.visited.all():
            return self._home_indoor()
        out = None
        if self.state == "bypass":
            out = self._do_bypass()
        elif self.state == "scan":
            out = self._do_scan()
        elif self.state == "enter":
            out = self._do_enter()
        if out is not None:
            return out
        if self.state == "exit":
            if self._exit_since is None:
                self._exit_since = self.t
            near = 0.8 if self.t - self._exit_since < 20.0 else 2.0
            if math.hypot(self._resume[0] - x, self._resume[1] - y) < near:
                self._exit_since = None
                self.state, self._resume = "explore", None
            else:
                return self.navigate(self._trail_goal(self._resume), key=("exit", self._resume), bug=False)
        return self._explore()

    def _home_indoor(self) -> tuple[float, float]:
        """Home: along the breadcrumbs, then down the hallway to its end wall.

        The start zone is the hallway's first ``2.5`` m, the rover started facing along the
        hallway with the end wall behind it: the wall is a landmark that odometry (which drifts a
        metre or two over a mission) is not. Near the odometry origin the rover drives the way
        opposite its starting heading, centred between the walls, until the wall ahead stops it.
        """
        x, y = self.odo.x, self.odo.y
        if self._wall_home is None and math.hypot(x, y) < self.home_wall_m:
            self._wall_home = self.t
        if self._wall_home is not None and self.t - self._wall_home < 40.0 and not self._searching_home:
            self.state = "home-wall"
            if float(self.ranges[0]) < 0.7 and abs(wrap(self.heading - self.home_heading - math.pi)) < 0.4:
                self._searching_home = True  # at the wall and not home: circle the odometry origin
            else:
                return self.navigate_dir(wrap(self.home_heading + math.pi), "home-wall", speed=0.6,
                                         window=math.radians(60.0), centre=True)
        self.state = "home"
        return self._home(trail=True)

    def _lit_sides(self) -> dict[float, list[int]]:
        """Lit, unvisited targets by side of the hallway (+1 left of the way explored, -1 right)."""
        tr = self.tracker
        flip = 1.0 if abs(wrap(self.heading - self._explore_dir)) < 0.5 * math.pi else -1.0
        sides: dict[float, list[int]] = {}
        for i in range(tr.n):
            if tr.lit[i] and not tr.visited[i] and tr.side[i] != 0.0:
                sides.setdefault(tr.side[i] * flip, []).append(i)
        return sides

    def _in_hallway(self) -> bool:
        """Walls close on both sides across the way being explored (not in a doorway or a room)."""
        side = [min(float(self.roomy[dir_index(self._explore_dir + s * math.radians(a))]) for a in (80, 90, 100))
                for s in (1.0, -1.0)]
        return side[0] + side[1] < 4.0

    def _explore(self) -> tuple[float, float]:
        self.state = "explore"
        x, y = self.odo.x, self.odo.y
        aligned = abs(wrap(self.heading - self._explore_dir)) < math.radians(25.0) and self._in_hallway()
        sides = self._lit_sides() if aligned else {}
        for side in (1.0, -1.0):
            if aligned:
                self._side_dists[side].append(
                    float(self.free[dir_index(self._explore_dir + side * 0.5 * math.pi)]))
            else:
                self._side_dists[side].clear()
        for side, targets in sides.items():
            o = self._opening(side)
            if o is None or any(ps in (side, 0.0) and math.hypot(px - x, py - y) < 1.5
                                for px, py, ps in self._rejected):
                continue
            self._resume = (x, y)
            self._scan = {"opening": o, "side": side, "turned": 0.0, "prev": self.heading,
                          "targets": {i: self.tracker.side[i] for i in targets}, "flips": {}}
            self.state = "scan"
            out = self._do_scan()
            if out is not None:
                return out
            self.state = "explore"
        across = max(float(self.free[dir_index(self._explore_dir + math.radians(a))]) for a in range(-35, 40, 5))
        if abs(wrap(self._explore_dir - self.heading)) < math.radians(30.0) and across < 2.2 \
                and float(self.ranges[0]) < 2.8:
            if self._start_bypass():
                return self._do_bypass()
            self._explore_dir = wrap(self._explore_dir + math.pi)  # the hallway's end: turn back
            self._reversals += 1
            self.turn_back(self._explore_dir)
            out = self._turning()
            if out is not None:
                return out
        speed = self.seek_speed if sides else self.cruise_speed
        return self.navigate_dir(self._explore_dir, ("explore", self._reversals), speed=speed,
                                 window=math.radians(60.0), centre=True)

    def _do_scan(self) -> tuple[float, float] | None:
        """Turn towards the opening's side until the lit targets there flip: is one of them through it?"""
        sc = self._scan
        tr = self.tracker
        sc["turned"] += abs(wrap(self.heading - sc["prev"]))
        sc["prev"] = self.heading
        for i, side in sc["targets"].items():
            if i not in sc["flips"] and tr.lit[i] and (tr.side[i] != side or tr.side[i] == 0.0):
                sc["flips"][i] = self.heading
        match = [i for i, b in sc["flips"].items() if abs(wrap(b - sc["opening"])) < self.match_rad]
        pending = [i for i in sc["targets"] if i not in sc["flips"] and tr.lit[i]]
        if match:
            self._target = match[0]
            self.state = "enter"
            self._enter_dir = sc["opening"]
            self._enter_since = self.t
            return self._do_enter()
        past = sc["side"] * wrap(self.heading - sc["opening"]) > self.match_rad  # turned past the opening
        if not pending or past or sc["turned"] > math.pi or self.hazard > 0.7:
            x, y = self.odo.x, self.odo.y
            self._rejected.append((x, y, sc["side"]))
            self._rejected = [r for r in self._rejected if math.hypot(r[0] - x, r[1] - y) < 30.0]
            self.state = "explore"
            return None
        return 0.0, sc["side"] * self.omega_max

    def _do_enter(self) -> tuple[float, float] | None:
        """Through the opening towards the target; out again when it is visited or this was no way in."""
        i = self._target
        tr = self.tracker
        x, y = self.odo.x, self.odo.y
        if tr.visited[i]:
            self.state = "exit"
            return None
        sx, sy = self._resume
        through = (x - sx) * math.cos(self._enter_dir) + (y - sy) * math.sin(self._enter_dir)
        if (self.t - self._enter_since > 8.0 and through < 1.5) or self.t - self._enter_since > self.enter_patience_s \
                or self.hazard > 0.7:
            self._rejected.append((sx, sy, 0.0))  # not a way in after all (side 0: any target)
            self.state = "exit"
            return None
        if tr.lit[i] and tr.known[i]:
            ex, ey = tr.estimate[i]
            if math.hypot(ex - x, ey - y) < 0.8:
                tr.push(i, x, y)
            goal = tr.estimate[i]
        else:
            d = self._enter_dir
            goal = (x + 3.0 * math.cos(d), y + 3.0 * math.sin(d))
        return self.navigate(goal, speed=0.6, key=("enter", i))

    def _opening(self, side: float) -> float | None:
        """World direction of a doorway on ``side`` of the hallway, once the rover is abreast of its middle.

        A doorway: free space reaching at least 1 m beyond the wall line on that side (the wall's
        distance is the nearest side reading of the last few seconds).
        """
        dists = self._side_dists[side]
        if len(dists) < dists.maxlen // 3:
            return None  # not yet driven along this wall long enough to know where it is
        wall = min(dists)
        offs = []
        for off in range(50, 135, 5):
            free = self.free[dir_index(self._explore_dir + side * math.radians(off))]
            if free >= self.opening_m and free * math.sin(math.radians(off)) >= wall + 1.0:
                offs.append(off)
        if not offs:
            return None
        centre = 0.5 * (min(offs) + max(offs))
        if centre < 85.0 and max(offs) < 130:  # still ahead: come abreast of it first
            return None
        return self._explore_dir + side * math.radians(centre)
