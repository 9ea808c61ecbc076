"""The sensor-only heuristics: the research's comparison row for the NEAT champions.

The planners of ``sim.planners`` read the floor plan, plan paths on a grid and know the patrol
schedule: a privileged upper bound, not the research's heuristics. The controllers here see
**only the observation vector the NEAT network gets**, decoded by input name with the env's
``SensorLayout`` (LIDAR sectors or rays, compass, target beacons or the goal vector, tilt,
hazard), plus memory they build themselves (``memory``):

* dead reckoning: the compass heading integrated with the speed they commanded, scaled by the
  drive's slope response (from the tilt inputs; ``sim.worlds.features.slope_traction`` is the
  rover's calibration, not the map) and zeroed when the LIDAR proves the rover stood still;
* a short-memory free-space map in the odometry frame: a sector reports the *minimum* range over
  its wedge, so the whole wedge is free up to that range; wedges carved over the last seconds
  show a 1.4 m doorway through 22.5 degree sectors, which one scan cannot;
* a breadcrumb trail (cells driven through): the way back out of a room, or home indoors, is a
  breadth-first path over ground known to be passable;
* target bearings from the beacons: a beacon's left/right bit flips when the heading crosses the
  bearing, so the compass heading at a flip *is* the bearing. A beacon that goes dark while the
  rover was closing in on it was visited (it cannot leave the 5 m range while getting closer);
  one that goes dark otherwise is remembered, position estimated, and revisited later;
* timers: their own mission clock (steps x control period), patience per waypoint.

From the env they take only what a controller is configured with before it starts: the sensor
layout, the control period, the drive limits and the mission time limit, read once in
``__init__``. No reference to the env is kept, so they cannot read the world, the pose or the
visit flags even by accident (``tests/sim/test_sim_reactive_baselines.py`` runs them on an env
stand-in that has nothing else).

Shared behaviour (``ReactiveBaseline`` in ``base``, from the parts in ``navigation`` and ``reflexes``):

* local navigation: among 72 headings, those whose swept corridor (the body's width, preferably
  with a margin) the free-space map shows free for a look-ahead distance, the one closest to the
  goal bearing (with hysteresis); speed falls with the free distance ahead, never meeting
  anything at 0.5 m/s (a severe impact ends the episode);
* bug-style boundary following when that stalls: keep a wall on one side at a set distance
  (left/right-hand rule) until the goal is closer than where following began and its direction
  is free, or the obstacle has been gone round (then the other side next time); the side flips,
  with a doubled time limit, when it takes too long;
* turning back on an arc or as a three-point turn, never on the spot: turning on the spot and
  driving back nets no displacement, and the env ends an episode that moves under 0.5 m in 5 s;
  a stagnation guard drives out a metre when the last seconds came close to that;
* a hazard rule: the level falls off linearly over 3 m outside a fire or plume, so its gradient,
  fitted over the last metres driven, points at the hazard; above a threshold the wanted heading
  is turned to slide along the level's contour (away from it when very close).

Scenario logic (one module each: ``indoor``, ``rescue``, ``inspection``):

* ``ReactiveRoomSearch`` (indoor): drive the hallway, centred, away from the exit; at an opening
  on a side where a target is lit, turn towards it until the beacon flips and go in only if that
  bearing points through the opening; once the target is visited, back along the breadcrumbs to
  the hallway; turn back at the hallway's end; at the same dead end a second time with targets
  still missing, follow walls through the rooms to get round it (debris can close the hallway;
  side doors between rooms keep the floor solvable); home along the breadcrumbs after all five.
  With ``goal_mode="vector"`` the same routine, the goal's bearing read from the vector.
* ``ReactiveSpiralSearch`` (rescue): outward concentric square rings round the base in the
  odometry frame, from 24 m half-side (no survivor is within 25 m of the base), lanes 12 m apart
  (twice the beacon range plus a survivor's size), diverting to a survivor whose beacon lights;
  sweep points given up against something far out mark the area's edge; home (towards the
  odometry origin) after three, or four when time allows; with fewer than three it searches to
  the end. With the goal vector it goes greedily where the vector points instead of sweeping.
* ``ReactiveCheckpointSearch`` (inspection): greedy to the nearest checkpoint bearing: the goal
  vector points at the nearest unvisited checkpoint, then home; Bug2 round equipment, fences and
  shut gates, with the distance closed on a saturated (bearing-only) goal integrated from its own
  motion. A beacon layout gives no bearing beyond 5 m: it sweeps like the rescue
  controller, then heads home by dead reckoning.

The scenario registry (``sim.scenarios``) names each as its ``heuristic``; ``sim.baselines`` builds them.
"""
