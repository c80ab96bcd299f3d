"""The VMC protocol's pose (what VSeeFace, Warudo, VNyan, Blender's VMC4B, Unity's EVMC4U and Unreal's
VMC4UE receive over OSC): the full-body skeleton's pose (motion.body.full) as VMC's root and bone
transforms in Unity's frame, the OSC messages of a frame, and the way back.

This module owns the mapping (no sockets: nodes/vmc_sender.py sends what it builds):
- the bone names: ``UNITY_BONES``, the humanoid BVH's names (motion.formats.humanoid_bvh: Hips,
  Spine, Chest, Neck, Head, LeftShoulder, LeftArm, LeftForeArm, LeftHand, LeftUpLeg, LeftLeg,
  LeftFoot, the right side alike) to Unity's ``HumanBodyBones`` (Hips, Spine, Chest, Neck, Head,
  LeftShoulder, LeftUpperArm, LeftLowerArm, LeftHand, LeftUpperLeg, LeftLowerLeg, LeftFoot, ...),
  which the VMC protocol names its bones by. Unity's optional UpperChest, toes, eyes, jaw and fingers
  are not sent: a receiver keeps a bone it is not sent at its rest;
- the frame: ours is right-handed (+X the character's left, +Y up, +Z forward, facing +Z in the
  T-pose rest: design/CONVENTIONS.md); Unity's is left-handed (+X right, +Y up, +Z forward), and a
  Unity humanoid faces +Z. The same body in both is our frame mirrored in X: positions (-x, y, z),
  and a rotation R becomes M·R·M with M = diag(-1, 1, 1), whose quaternion (x, y, z, w) is
  (x, -y, -z, w) (a mirror keeps the angle of a rotation and maps its axis a to -M·a, since an
  axis is a pseudovector: (ax, -ay, -az)). Both maps are their own inverse;
- the rest: every joint's rest frame is the world's axes in the T-pose (motion.body.full), as in a
  VRM-normalised avatar (every bone's local rotation the identity in its T-pose, its axes the
  model's), the avatars VMC is made for; so a joint's local rotation is the bone's
  ``Transform.localRotation`` as it is, with no per-bone correction;
- the root: ``/VMC/Ext/Root/Pos`` is the avatar's root on the floor under the hips (x, 0, z), not
  turned (the hips carry the heading), and the ``Hips`` bone's local position its height above it
  (0, y, 0), as a Unity humanoid's root and hips are; a receiver that moves the root walks the
  character over the floor, one that also applies the hips' position gets its height. Every other
  bone's local position is its rest offset from its parent (FullBody.rest_offsets), mirrored;
- a frame's messages (``frame_messages``): Root/Pos, Bone/Pos per bone, /VMC/Ext/OK (V2.5: loaded 1,
  calibrated 3, normal mode 0) and /VMC/Ext/T (the pose's time); one OSC bundle per frame is the
  sender's choice (the spec: packets may be bundled; Virtual Motion Capture bundles against load);
- the way back (``read_frame``, ``pose_from_vmc``, ``vmc_world_positions``): what a receiver
  rebuilds, for tests and tools. Reading checks each message's arguments (count, types) and names
  the address and bone of anything wrong.

The protocol: https://protocol.vmc.info/english (Performer -> Marionette: Root/Pos, Bone/Pos,
OK, T; Unity's left-handed coordinates; port 39539 by default).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from motion.body.full import HUMANOID_JOINTS, HUMANOID_PARENTS, FullBody, euler_zxy_matrix, matrix_euler_zxy

DEFAULT_PORT = 39539
ROOT_ADDRESS = "/VMC/Ext/Root/Pos"
BONE_ADDRESS = "/VMC/Ext/Bone/Pos"
OK_ADDRESS = "/VMC/Ext/OK"
TIME_ADDRESS = "/VMC/Ext/T"
ROOT_NAME = "root"
# /VMC/Ext/OK V2.5: loaded (a model's bones are being sent), calibration state 3 (calibrated),
# calibration mode 0 (normal). V2.7's fourth value (tracking status) is left out: the reference
# receiver takes one or three values.
OK_ARGS = (1, 3, 0)

UNITY_BONES = {
    "Hips": "Hips", "Spine": "Spine", "Chest": "Chest", "Neck": "Neck", "Head": "Head",
    "LeftShoulder": "LeftShoulder", "LeftArm": "LeftUpperArm", "LeftForeArm": "LeftLowerArm", "LeftHand": "LeftHand",
    "RightShoulder": "RightShoulder", "RightArm": "RightUpperArm", "RightForeArm": "RightLowerArm",
    "RightHand": "RightHand",
    "LeftUpLeg": "LeftUpperLeg", "LeftLeg": "LeftLowerLeg", "LeftFoot": "LeftFoot",
    "RightUpLeg": "RightUpperLeg", "RightLeg": "RightLowerLeg", "RightFoot": "RightFoot",
}
BONE_NAMES = tuple(UNITY_BONES[j] for j in HUMANOID_JOINTS)   # Unity's names in HUMANOID_JOINTS order

_MIRROR = np.array([-1.0, 1.0, 1.0])
_MIRROR_Q = np.array([1.0, -1.0, -1.0, 1.0])


class VmcError(ValueError):
    """A pose that cannot be sent, or VMC messages that cannot be read (names what and where)."""


def to_unity_positions(v) -> np.ndarray:
    """(..., 3) positions between our frame and Unity's (X mirrored; its own inverse)."""
    return np.asarray(v, dtype=np.float64) * _MIRROR


def to_unity_quaternions(q) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w) between our frame and Unity's: M·R·M is (x, -y, -z, w)
    (module docstring; its own inverse)."""
    return np.asarray(q, dtype=np.float64) * _MIRROR_Q


class VmcPose(NamedTuple):
    """N frames of VMC transforms, Unity's frame, metres; quaternions (x, y, z, w), w >= 0."""

    root_position: np.ndarray    # (N, 3) the avatar's root (floor under the hips)
    root_rotation: np.ndarray    # (N, 4)
    bone_position: np.ndarray    # (N, J, 3) local positions, BONE_NAMES order
    bone_rotation: np.ndarray    # (N, J, 4) local rotations; NaN where the pose's rotation is not finite


def _quaternions(r: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) quaternions x, y, z, w with w >= 0; NaN where not finite."""
    flat = r.reshape(-1, 3, 3)
    out = np.full((len(flat), 4), np.nan)
    ok = np.isfinite(flat).all(axis=(1, 2))
    if ok.any():
        q = Rotation.from_matrix(flat[ok]).as_quat()
        out[ok] = np.where(q[:, 3:4] < 0, -q, q)   # q and -q are one rotation: one of them, always
    return out.reshape(r.shape[:-2] + (4,))


def vmc_pose(root_position, rotations, body: FullBody) -> VmcPose:
    """The VMC transforms of N frames of the full body: root_position (N, 3) the Hips in our world
    frame (metres), rotations (N, J, 3) local BVH Z, X, Y degrees in HUMANOID_JOINTS order
    (BodyPoseFrame's), body the bone lengths (the bones' local positions). A joint whose rotation is
    not finite gets a NaN quaternion (not sent); a root that is not finite is an error."""
    if not isinstance(body, FullBody):
        raise VmcError(f"vmc_pose: body must be a motion.body.full.FullBody, got {type(body).__name__}")
    root_position = np.asarray(root_position, dtype=np.float64)
    rotations = np.asarray(rotations, dtype=np.float64)
    if rotations.ndim != 3 or rotations.shape[1:] != (len(HUMANOID_JOINTS), 3):
        raise VmcError(f"vmc_pose: rotations must be (N, {len(HUMANOID_JOINTS)}, 3) degrees in HUMANOID_JOINTS "
                       f"order, got {rotations.shape}")
    n = len(rotations)
    if root_position.shape != (n, 3):
        raise VmcError(f"vmc_pose: root_position must be ({n}, 3) like rotations' frames, got {root_position.shape}")
    bad = np.flatnonzero(~np.isfinite(root_position).all(axis=1))
    if bad.size:
        raise VmcError(f"vmc_pose: frame {bad[0]}: the root position {root_position[bad[0]].tolist()} is not finite")
    hips = to_unity_positions(root_position)
    root = hips * [1.0, 0.0, 1.0]                      # on the floor under the hips
    offsets = body.rest_offsets()
    bone_position = np.broadcast_to(to_unity_positions([offsets[j] for j in HUMANOID_JOINTS]),
                                    (n, len(HUMANOID_JOINTS), 3)).copy()
    bone_position[:, 0] = hips - root                  # the hips' height above the root
    bone_rotation = to_unity_quaternions(_quaternions(euler_zxy_matrix(rotations)))
    root_rotation = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    return VmcPose(root, root_rotation, bone_position, bone_rotation)


def frame_messages(pose: VmcPose, i: int, time_s: float) -> list[tuple[str, tuple]]:
    """Frame `i` of `pose` as VMC's (address, arguments) in sending order: Root/Pos, Bone/Pos per bone
    whose rotation is finite, OK, T (`time_s`, the sender's relative time in seconds). Floats are
    Python floats and ints Python ints, for the OSC type tags (f, i, s)."""
    def floats(*arrays):
        return tuple(float(v) for a in arrays for v in a)

    out = [(ROOT_ADDRESS, (ROOT_NAME,) + floats(pose.root_position[i], pose.root_rotation[i]))]
    for j, name in enumerate(BONE_NAMES):
        if np.isfinite(pose.bone_rotation[i, j]).all():
            out.append((BONE_ADDRESS, (name,) + floats(pose.bone_position[i, j], pose.bone_rotation[i, j])))
    out.append((OK_ADDRESS, OK_ARGS))
    out.append((TIME_ADDRESS, (float(time_s),)))
    return out


class VmcFrame(NamedTuple):
    """One frame as a receiver reads it (Unity's frame)."""

    time_s: float
    root: tuple[np.ndarray, np.ndarray] | None          # (position (3,), rotation (4,)), None if not sent
    bones: dict                                         # Unity bone name -> (position (3,), rotation (4,))


def _transform_args(address: str, args, where: str) -> tuple[str, np.ndarray, np.ndarray]:
    if len(args) < 8:
        raise VmcError(f"{where}: {address} has {len(args)} argument(s), expected a name and 7 floats")
    name, values = args[0], args[1:8]
    if not isinstance(name, str):
        raise VmcError(f"{where}: {address}'s first argument must be a name (string), got {name!r}")
    if not all(isinstance(v, float) for v in values):
        raise VmcError(f"{where}: {address} {name!r}: arguments 2-8 must be floats, got {list(values)!r}")
    v = np.array(values, dtype=np.float64)
    if not np.isfinite(v).all():
        raise VmcError(f"{where}: {address} {name!r}: a value is not finite ({v.tolist()})")
    return name, v[:3], v[3:]


def read_frame(messages, where: str = "bundle") -> VmcFrame:
    """One frame from its (address, arguments) messages (a bundle as a receiver gets it): the root,
    the bones by name, and the time of /VMC/Ext/T. Unknown addresses and extra arguments are ignored
    (the protocol's rule); too few arguments or the wrong types are a VmcError naming the address."""
    root, bones, time_s = None, {}, None
    for address, args in messages:
        if address == ROOT_ADDRESS:
            _, p, q = _transform_args(address, args, where)
            root = (p, q)
        elif address == BONE_ADDRESS:
            name, p, q = _transform_args(address, args, where)
            bones[name] = (p, q)
        elif address == TIME_ADDRESS:
            if not args or not isinstance(args[0], float):
                raise VmcError(f"{where}: {address} must carry the time as a float, got {list(args)!r}")
            time_s = float(args[0])
    if time_s is None:
        raise VmcError(f"{where}: no {TIME_ADDRESS} message")
    return VmcFrame(time_s, root, bones)


def _unity_world(frame: VmcFrame) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (J, 3, 3) and positions (J, 3) of the bones in Unity's frame, by FK from the
    root and the bones' local transforms (what a receiver's avatar does with them)."""
    if frame.root is None:
        raise VmcError(f"frame at {frame.time_s} s: no {ROOT_ADDRESS} message")
    missing = [b for b in BONE_NAMES if b not in frame.bones]
    if missing:
        raise VmcError(f"frame at {frame.time_s} s: no {BONE_ADDRESS} for {missing}")
    rot = np.empty((len(BONE_NAMES), 3, 3))
    pos = np.empty((len(BONE_NAMES), 3))
    root_r = Rotation.from_quat(frame.root[1]).as_matrix()
    for j, name in enumerate(BONE_NAMES):
        p, q = frame.bones[name]
        parent = HUMANOID_PARENTS[j]
        pr, pp = (root_r, frame.root[0]) if parent < 0 else (rot[parent], pos[parent])
        rot[j] = pr @ Rotation.from_quat(q).as_matrix()
        pos[j] = pp + pr @ p
    return rot, pos


def vmc_world_positions(frame: VmcFrame) -> np.ndarray:
    """(J, 3) the joints' world positions in our frame (HUMANOID_JOINTS order) that a frame's
    transforms put them at: FK in Unity's frame, mirrored back."""
    return to_unity_positions(_unity_world(frame)[1])


def pose_from_vmc(frames) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The full body's pose from received frames: root_position (N, 3) the Hips in our world frame,
    rotations (N, J, 3) local BVH Z, X, Y degrees (continuous along the frames) and the bones' local
    positions (N, J, 3) in our frame (rest offsets; the Hips' its place relative to the root)."""
    frames = list(frames)
    n, jn = len(frames), len(BONE_NAMES)
    root = np.empty((n, 3))
    local = np.empty((n, jn, 3, 3))
    offsets = np.empty((n, jn, 3))
    for i, f in enumerate(frames):
        world_r, world_p = _unity_world(f)
        root[i] = to_unity_positions(world_p[0])
        for j, name in enumerate(BONE_NAMES):
            p, q = f.bones[name]
            offsets[i, j] = to_unity_positions(p)
            local[i, j] = Rotation.from_quat(to_unity_quaternions(q)).as_matrix()
        # the Hips' rotation relative to the world, not to a turned root
        local[i, 0] = Rotation.from_quat(to_unity_quaternions(f.root[1])).as_matrix() @ local[i, 0]
    rotations = np.stack([matrix_euler_zxy(local[:, j]) for j in range(jn)], axis=1) if n else np.empty((0, jn, 3))
    return root, rotations, offsets
