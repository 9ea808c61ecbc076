"""The privileged planners: the upper-bound reference row of each scenario, not a fair opponent.

They read the env's world directly (floor plan, rubble, gates, the patrol schedule), plan on an
occupancy grid and follow the plan; a sensor-driven network cannot know any of that, so their
scores bound what the simulator allows rather than measure a fair rival. The sensor-only
comparison row, which sees only the observation vector, is ``sim.heuristics``.

* ``indoor``: ``GreedyRoomHeuristic``, nearest unvisited target room by path length, then home;
* ``field``: ``FieldPlanner``, the indoor planner retuned for open ground (the base of the next two);
* ``rescue``: ``SpiralSweepHeuristic``, an outward square spiral from the base, detours to lit beacons;
* ``inspection``: ``GreedyCheckpointHeuristic``, nearest checkpoint by travel time, gates planned as shut.

The scenario registry (``sim.scenarios``) names each as its ``planner``; ``sim.baselines`` builds them.
"""
