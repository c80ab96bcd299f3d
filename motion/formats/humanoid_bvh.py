"""Writing the full-body skeleton (motion.body.full) as a humanoid BVH that rigging tools recognise.

This module owns the mapping from a ``motion.body.full.FullPose`` to BVH text: the standard
humanoid hierarchy ``HUMANOID_JOINTS`` with the HumanIK/Mixamo names (``Hips`` root; ``Spine``,
``Chest``, ``Neck``, ``Head``; ``LeftShoulder`` (clavicle), ``LeftArm``, ``LeftForeArm``,
``LeftHand``; ``LeftUpLeg``, ``LeftLeg``, ``LeftFoot``; the right side alike), which Blender's
retargeting add-ons and MotionBuilder's characterisation map by default.

- Rest pose: the skeleton's T-pose (facing +Z, +X the character's left, Y up), OFFSETs from
  ``FullBody.rest_offsets()`` in metres (Blender's importer at its defaults takes them as metres
  and turns Y up into its Z up, as for the seed's character BVH, motion.formats.character_bvh).
- Channels: the root ``Xposition Yposition Zposition Zrotation Xrotation Yrotation`` (its OFFSET
  0, the position in the channels), every other joint ``Zrotation Xrotation Yrotation``: the
  FullPose's rotations as they are (BVH's R = Rz·Rx·Ry local to the parent), each channel
  unwrapped along time so Euler curves stay continuous for interpolating importers.
- End Sites: the head's top, the hands along the forearm, the feet forward (``FullBody.end_sites``).
"""
from __future__ import annotations

import numpy as np

from motion.body.full import HUMANOID_JOINTS, HUMANOID_PARENTS, FullBody
from motion.formats.character_bvh import CharacterBvhError, continuous_degrees, format_numbers, frame_time

ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
JOINT_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")


class HumanoidBvhError(CharacterBvhError):
    """Input that cannot be written as a humanoid BVH (names the argument, frame, joint and channel)."""


def _check(stamps, root_position, rotations, body):
    if not isinstance(body, FullBody):
        raise HumanoidBvhError(f"body must be a motion.body.full.FullBody, got {type(body).__name__}")
    rotations = np.asarray(rotations, dtype=np.float64)
    if rotations.ndim != 3 or rotations.shape[1:] != (len(HUMANOID_JOINTS), 3) or rotations.shape[0] < 1:
        raise HumanoidBvhError(f"rotations must have shape (N >= 1, {len(HUMANOID_JOINTS)}, 3) in HUMANOID_JOINTS "
                               f"order, got {rotations.shape}")
    n = rotations.shape[0]
    root_position = np.asarray(root_position, dtype=np.float64)
    if root_position.shape != (n, 3):
        raise HumanoidBvhError(f"root_position must have shape ({n}, 3) like rotations' frames, got {root_position.shape}")
    for what, arr in (("root_position", root_position), ("rotations", rotations)):
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            f, *rest = bad[0]
            where = (f"joint {HUMANOID_JOINTS[rest[0]]!r}, {JOINT_CHANNELS[rest[1]]}" if what == "rotations"
                     else "XYZ"[rest[0]])
            raise HumanoidBvhError(f"{what} frame {f}, {where} is not finite ({arr[tuple(bad[0])]!r}); "
                                   f"BVH cannot hold a missing value: fill or drop the frame first")
    try:
        dt = frame_time(stamps, n)
    except CharacterBvhError as e:
        raise HumanoidBvhError(str(e).replace("times", "stamps")) from None
    return root_position, rotations, dt


def write_humanoid_bvh(stamps, root_position, rotations, body: FullBody) -> str:
    """BVH text of the full-body skeleton: stamps (N,) uniformly spaced seconds (or the frame time),
    root_position (N, 3) metres, rotations (N, J, 3) degrees (motion.body.full.FullPose's), body
    the bone lengths. Blender's importer at its defaults puts every joint where full_body_fk does."""
    root_position, rotations, dt = _check(stamps, root_position, rotations, body)
    offsets = body.rest_offsets()
    ends = body.end_sites()
    children = {j: [k for k, p in enumerate(HUMANOID_PARENTS) if p == j] for j in range(len(HUMANOID_JOINTS))}
    lines = ["HIERARCHY"]
    order: list[int] = []

    def emit(j: int, depth: int) -> None:
        name, pad = HUMANOID_JOINTS[j], "  " * depth
        root = HUMANOID_PARENTS[j] < 0
        channels = ROOT_CHANNELS if root else JOINT_CHANNELS
        lines.append(f"{pad}{'ROOT' if root else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {format_numbers(np.zeros(3) if root else offsets[name] + 0.0)}")
        lines.append(f"{pad}  CHANNELS {len(channels)} {' '.join(channels)}")
        order.append(j)
        for k in children[j]:
            emit(k, depth + 1)
        if name in ends:
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET {format_numbers(ends[name] + 0.0)}")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    emit(0, 0)
    columns = [root_position]
    for j in order:
        columns.append(np.column_stack([continuous_degrees(rotations[:, j, c]) for c in range(3)]))
    motion = np.concatenate(columns, axis=1)
    lines += ["MOTION", f"Frames: {rotations.shape[0]}", f"Frame Time: {dt:.9g}"]
    lines += [format_numbers(row) for row in motion]
    return "\n".join(lines) + "\n"
