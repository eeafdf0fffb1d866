"""The team as networked programs: one process per robot, one world process, over Zenoh.

- :mod:`~coopmanip.runtime.wire`: the versioned binary format of every packet;
- :mod:`~coopmanip.runtime.keys`: the Zenoh key layout (who publishes and subscribes what);
- :mod:`~coopmanip.runtime.transport`: Zenoh sessions, publishers and receive queues;
- :mod:`~coopmanip.runtime.robot_node`: ``coopmanip robot`` (runs the unchanged
  ``robot_step``);
- :mod:`~coopmanip.runtime.world_node`: ``coopmanip world`` (load physics and sensors);
- :mod:`~coopmanip.runtime.launcher`: ``coopmanip launch`` (world + n robots on loopback).
"""

#: how the world paces its rounds: ``lockstep`` (as fast as every robot answers) or
#: ``realtime`` (on the wall clock); here, not in ``runtime.common``, so that building the
#: command line does not import the engine
MODES = ("lockstep", "realtime")
