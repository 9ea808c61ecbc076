"""Software in the loop: the compiled firmware as its own process against the simulator.

`hil.sitl` runs the lockstep loop; `hil.can_link`/`hil.vcan`/`hil.can_db` and `hil.mavlink_link`
are the two buses; `hil.core_model` is the Python mirror of the firmware's core that every reply
is checked against; `hil.build` renders and compiles `firmware_templates/firmware/`. See docs/sitl.md.
"""
