"""Writing the character's skeleton and motion as BVH (Biovision Hierarchy) text.

This module owns the mapping from the seed's 15 degrees of freedom (``motion.body.model.JOINT_COLUMNS``)
to a BVH skeleton that Blender, MotionBuilder and bvhio import as is:

* The ROOT is ``Head`` (3 position channels, rotation channels always 0: the model has no root
  rotation). Fixed joints ``Neck`` (centre of the shoulders) and ``Pelvis`` (centre of the hips)
  place the limb bases at the character's offsets from the head; their channels are always 0.
* Rest pose: a T-pose for the arms (left arm along +X, right arm along -X) and legs straight down.
  Every limb's rest direction is ``Rz(-alpha) * (+X)`` with alpha = 0 (left arm), 180 (right arm),
  90 (legs), so the conventions' FK ``u = Ry(θ1) Rz(θ2) (+X)`` becomes, exactly,
  shoulder/hip = ``Ry(θ1) Rx(0) Rz(θ2 + alpha)`` and elbow/knee = ``Rz(θ3)`` about the limb
  plane's normal. With the channel order ``Yrotation Xrotation Zrotation`` the middle (X) angle is
  always 0, so the Euler decomposition never meets gimbal lock (arms hanging at θ2 = -90° included).
* Hands keep the forearm's direction (End Site along it). Feet have no orientation in the model;
  each foot joint cancels its shin's rotation (channels ``Zrotation Xrotation Yrotation``), so its
  End Site always points forward (+Z, the way the character faces) at ankle height.
* Angle channels are unwrapped along time (they may leave ±180°), so Euler curves stay continuous
  for interpolating importers; the rotations are unchanged.

Units: BVH has no unit field. The default is **metres** because Blender's BVH importer takes the
numbers as scene units (metres) with its default Scale 1.0 and maps the BVH's Y-up / -Z-forward
frame to Blender's Z-up with its default axes, so the character imports at its true size, standing
on the floor and facing Blender's front view without changing any option. ``units="cm"`` writes
centimetres for tools that assume them (MotionBuilder, CMU-style pipelines; Blender then needs
Scale 0.01). The root's OFFSET is 0 so readers that add the root offset to the root's position
channels and readers that replace it agree.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from motion.body.model import EFFECTORS, JOINT_COLUMNS, LIMB_BASES, LIMB_MIDDLES, LIMBS, Character

# Channel orders written (BVH: intrinsic, R = R_first · R_second · R_third).
LIMB_ROTATION_ORDER = ("Yrotation", "Xrotation", "Zrotation")
FOOT_ROTATION_ORDER = ("Zrotation", "Xrotation", "Yrotation")
ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition") + LIMB_ROTATION_ORDER

# alpha (degrees) per limb: the rest direction is Rz(-alpha)·(+X); see the module docstring.
LIMB_REST_ALPHA = {"LeftArm": 0.0, "RightArm": 180.0, "LeftLeg": 90.0, "RightLeg": 90.0}
# End Site lengths as fractions of the limb's lower segment (the model has no hand or foot size).
HAND_LENGTH_OF_FOREARM = 0.3
FOOT_LENGTH_OF_SHIN = 0.35

UNIT_SCALE = {"m": 1.0, "cm": 100.0}
# Largest deviation of a time stamp from its uniform slot t0 + i·dt, as a fraction of dt.
MAX_TIME_JITTER = 0.1


class CharacterBvhError(ValueError):
    """Input that cannot be written as a character BVH (names the argument, frame and column)."""


@dataclass
class _Joint:
    name: str
    offset: np.ndarray                       # metres, in the parent's rest frame
    channels: tuple[str, ...]
    children: list["_Joint"] = field(default_factory=list)
    end_site: np.ndarray | None = None       # metres, for leaves


def _rest_direction(limb: str) -> np.ndarray:
    a = np.radians(-LIMB_REST_ALPHA[limb])
    return np.round([np.cos(a), np.sin(a), 0.0], 12) + 0.0   # exact axes, no "-0.000000" offsets


def character_skeleton(character: Character) -> _Joint:
    """The BVH joint tree of a character in its rest pose (head at the origin)."""
    offsets = character.limb_offsets()           # head -> LeftShoulder, RightShoulder, LeftHip, RightHip
    lengths = character.limb_lengths()
    neck_offset = np.array([0.0, -character.shoulder_drop, 0.0])
    pelvis_offset = np.array([0.0, -(character.hip_drop - character.shoulder_drop), 0.0])

    def limb_chain(i: int, parent_offset: np.ndarray) -> _Joint:
        limb = LIMBS[i]
        rest = _rest_direction(limb)
        is_leg = "Leg" in limb
        l1, l2 = lengths[i]
        end_channels = FOOT_ROTATION_ORDER if is_leg else LIMB_ROTATION_ORDER
        end_site = (np.array([0.0, 0.0, FOOT_LENGTH_OF_SHIN * l2]) if is_leg
                    else HAND_LENGTH_OF_FOREARM * l2 * rest)
        end = _Joint(EFFECTORS[i + 1], l2 * rest, end_channels, end_site=end_site)
        middle = _Joint(LIMB_MIDDLES[i], l1 * rest, LIMB_ROTATION_ORDER, [end])
        return _Joint(LIMB_BASES[i], offsets[i] - parent_offset, LIMB_ROTATION_ORDER, [middle])

    neck_world = neck_offset
    pelvis_world = neck_offset + pelvis_offset
    pelvis = _Joint("Pelvis", pelvis_offset, LIMB_ROTATION_ORDER,
                    [limb_chain(2, pelvis_world), limb_chain(3, pelvis_world)])
    neck = _Joint("Neck", neck_offset, LIMB_ROTATION_ORDER,
                  [limb_chain(0, neck_world), limb_chain(1, neck_world), pelvis])
    return _Joint("Head", np.zeros(3), ROOT_CHANNELS, [neck])


def _wrap180(deg: np.ndarray) -> np.ndarray:
    return (np.asarray(deg) + 180.0) % 360.0 - 180.0


def continuous_degrees(deg: np.ndarray) -> np.ndarray:
    """An angle series (N,) in degrees, first value in [-180, 180), then unwrapped along time."""
    return np.degrees(np.unwrap(np.radians(_wrap180(deg))))


def joint_channels(joints: np.ndarray) -> dict[str, np.ndarray]:
    """Channel values per BVH joint, name -> (N, k) in that joint's channel order (m, degrees)."""
    n = joints.shape[0]
    zeros = np.zeros(n)
    out = {
        "Head": np.column_stack([joints[:, 0], joints[:, 1], joints[:, 2], zeros, zeros, zeros]),
        "Neck": np.zeros((n, 3)),
        "Pelvis": np.zeros((n, 3)),
    }
    for i, limb in enumerate(LIMBS):
        t1, t2, t3 = (joints[:, 3 + 3 * i + k] for k in range(3))
        alpha = LIMB_REST_ALPHA[limb]
        # shoulder/hip = Ry(θ1)·Rx(0)·Rz(θ2 + alpha); elbow/knee = Rz(θ3) (channels Y X Z).
        out[LIMB_BASES[i]] = np.column_stack([continuous_degrees(t1), zeros, continuous_degrees(t2 + alpha)])
        out[LIMB_MIDDLES[i]] = np.column_stack([zeros, zeros, continuous_degrees(t3)])
        if "Leg" in limb:
            # Foot = inverse of the shin's world rotation Ry(θ1)·Rz(θ2+θ3+alpha): channels Z X Y.
            out[EFFECTORS[i + 1]] = np.column_stack([continuous_degrees(-(t2 + t3 + alpha)), zeros, continuous_degrees(-t1)])
        else:
            out[EFFECTORS[i + 1]] = np.zeros((n, 3))
    return out


def frame_time(times_or_frame_time, n: int) -> float:
    """The frame time (s) of N uniformly spaced stamps, or the frame time given (every BVH writer's
    check); CharacterBvhError naming the stamp that is not in its slot."""
    arr = np.asarray(times_or_frame_time, dtype=np.float64)
    if arr.ndim == 0:
        dt = float(arr)
        if not np.isfinite(dt) or dt <= 0:
            raise CharacterBvhError(f"frame_time must be a positive number of seconds, got {dt!r}")
        return dt
    if arr.shape != (n,):
        raise CharacterBvhError(f"times must have shape ({n},) like joints' frames, got {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise CharacterBvhError(f"times[{bad[0]}] is not finite ({arr[bad[0]]!r})")
    if n < 2:
        raise CharacterBvhError("a single frame has no frame time: pass frame_time (seconds) instead of times")
    steps = np.diff(arr)
    if np.any(steps <= 0):
        i = int(np.flatnonzero(steps <= 0)[0])
        raise CharacterBvhError(f"times must increase: times[{i + 1}] = {arr[i + 1]} after times[{i}] = {arr[i]}")
    dt = (arr[-1] - arr[0]) / (n - 1)
    jitter = np.abs(arr - (arr[0] + dt * np.arange(n)))
    worst = int(np.argmax(jitter))
    if jitter[worst] > MAX_TIME_JITTER * dt:
        raise CharacterBvhError(
            f"BVH needs uniformly spaced frames: times[{worst}] = {arr[worst]:.6f} s is "
            f"{jitter[worst]:.6f} s from its slot at frame time {dt:.6f} s; resample the motion first")
    return float(dt)


def uniform_frames(times, arrays, nominal_frame_time=None, angles=()):
    """Frames at uneven stamps (a live take: frames dropped, grabs late) put on the uniform grid a
    BVH needs: (grid (M,), [each array (M, ...)], resampled).

    Stamps that already pass :func:`frame_time` come back as they are (resampled False). Otherwise
    the grid runs from times[0] in steps of ``nominal_frame_time`` (the take's own rate, e.g. the
    capture's frame period), or the median step where none is given, and each array (N, ...) is
    interpolated linearly per column; the arrays named by index in ``angles`` are degrees, unwrapped
    along time first so a turn through +-180 is not interpolated the long way round. The arrays
    must be finite (fill gaps first)."""
    t = np.asarray(times, dtype=np.float64)
    arrays = [np.asarray(a, dtype=np.float64) for a in arrays]
    try:
        frame_time(t, t.size)
        return t, arrays, False
    except CharacterBvhError:
        if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise
    dt = float(nominal_frame_time) if nominal_frame_time else float(np.median(np.diff(t)))
    if not (np.isfinite(dt) and dt > 0):
        raise CharacterBvhError(f"nominal frame time must be a positive number of seconds, got {nominal_frame_time!r}")
    grid = t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt + MAX_TIME_JITTER)) + 1)
    out = []
    for k, a in enumerate(arrays):
        if a.shape[:1] != t.shape:
            raise CharacterBvhError(f"array {k}: expected {t.size} frames like times, got shape {a.shape}")
        flat = a.reshape(t.size, -1)
        if k in angles:
            flat = np.unwrap(flat, period=360.0, axis=0)
        res = np.stack([np.interp(grid, t, flat[:, c]) for c in range(flat.shape[1])], axis=1)
        out.append(res.reshape((grid.size,) + a.shape[1:]))
    return grid, out, True


def _check_joints(joints) -> np.ndarray:
    arr = np.asarray(joints, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != len(JOINT_COLUMNS) or arr.shape[0] < 1:
        raise CharacterBvhError(f"joints must have shape (N >= 1, {len(JOINT_COLUMNS)}) in JOINT_COLUMNS order, "
                                f"got {arr.shape}")
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        f, c = bad[0]
        raise CharacterBvhError(f"joints frame {f}, column {JOINT_COLUMNS[c]!r} is not finite ({arr[f, c]!r}); "
                                f"BVH cannot hold a missing value: fill or drop the frame first")
    return arr


def format_numbers(values) -> str:
    """A BVH line of numbers (six decimals), for every BVH this project writes."""
    return " ".join(f"{v:.6f}" for v in values)


def format_character_bvh(times_or_frame_time, joints, character: Character, units: str = "m") -> str:
    """BVH text of the character driven by ``joints``.

    times_or_frame_time: (N,) uniformly spaced time stamps (s) or the frame time (s).
    joints: (N, 15) in JOINT_COLUMNS order and units (m, degrees).
    units: "m" (default, Blender-ready) or "cm" — both offsets and root positions are scaled.
    """
    if not isinstance(character, Character):
        raise CharacterBvhError(f"character must be a motion.body.model.Character, got {type(character).__name__}")
    if units not in UNIT_SCALE:
        raise CharacterBvhError(f"units must be one of {sorted(UNIT_SCALE)}, got {units!r}")
    arr = _check_joints(joints)
    dt = frame_time(times_or_frame_time, arr.shape[0])
    scale = UNIT_SCALE[units]

    root = character_skeleton(character)
    channels = joint_channels(arr)
    lines = ["HIERARCHY"]
    order: list[str] = []

    def emit(joint: _Joint, depth: int) -> None:
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {joint.name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {format_numbers(joint.offset * scale)}")
        lines.append(f"{pad}  CHANNELS {len(joint.channels)} {' '.join(joint.channels)}")
        order.append(joint.name)
        for child in joint.children:
            emit(child, depth + 1)
        if joint.end_site is not None:
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET {format_numbers(joint.end_site * scale)}")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    emit(root, 0)
    motion = np.concatenate([channels[name] for name in order], axis=1)
    motion[:, :3] *= scale   # the root's position channels
    lines += ["MOTION", f"Frames: {arr.shape[0]}", f"Frame Time: {dt:.9g}"]
    lines += [format_numbers(row) for row in motion]
    return "\n".join(lines) + "\n"
