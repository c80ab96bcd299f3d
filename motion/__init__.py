"""The algorithms of the pipeline: pure functions over numpy arrays, no sockets, no processes, no files
opened here (text in, arrays out where a format is read).

Rooms, and which way their imports go (a test checks there is no circle among the modules, and
that each room imports only the rooms listed for it):

- ``motion.curves``: curves over time of any tracked point: track checks, B-splines, outliers,
  baseline smoothers, the benchmark's noise model. Imports no other room.
- ``motion.body``: the body model (effectors, characters, FK), the actor's body from a capture,
  scaling and retargeting, the length check, IK and joint limits. Imports ``curves``.
- ``motion.capture``: cameras and what they see: calibration (2..N cameras), the readers of
  calibrations users already have, marker and body-keypoint detection, triangulation, the
  synthetic rig. Imports ``body``, ``curves``.
- ``motion.formats``: motion files as text: BVH clips read and the character's BVH written, the
  CSV tables. Imports ``body``, ``curves``.

A new algorithm goes in the room of what it works on; a module that needs a room its room may not
import belongs one level up (a node or a tool), not here.
"""
