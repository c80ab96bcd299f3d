"""Reading real motion-capture clips (BVH) into the project's world frame.

This module owns the BVH text format on the way in (``parse_bvh``), its forward kinematics
(``bvh_world_positions``, honouring each joint's own channel order), and the conversion of a clip
into what the pipeline consumes: the five end-effector tracks in metres in the conventions' world
frame (``clip_effector_tracks``) and a character with the actor's own dimensions
(``fit_character_to_actor``). Text in, arrays out: the caller reads the file.

Choices where a BVH file says nothing:
- Joints. The five end-effectors (wrists and ankles for hands and feet), the shoulder and hip
  joints and the elbows and knees are found by name (``find_joints``) in the naming families of
  ``RIG_NAMINGS`` -- CMU/Daz ``lHand``, MotionBuilder/HumanIK ``LeftHand``, Mixamo
  ``mixamorig:LeftHand``, Unreal/Bandai-Namco ``hand_l``/``Hand_L``, Unity ``LeftUpperArm``, SMPL
  ``L_Wrist``, this project's own ``LeftElbow`` -- whatever the case, the separators and any prefix
  (a namespace or ``Character1_``). Anything else is named role by role (``joints=``,
  ``parse_joint_map``); an unknown rig is an error listing the joints the file has. These 13 are
  also the whole body's shoulders, elbows, hips and knees (``EffectorTracks.keypoints``); its head
  points (nose, ears) come only from joints of those names (``HEAD_POINT_JOINTS``): the common
  rigs have one head joint, and the points it lacks are said, never made up.
- Units. BVH has no unit field, so the unit is decided from the size of the skeleton: the bone path
  from a foot (ankle) up to the head, summed over the OFFSETs (pose independent), is a person's
  ankle-to-head-base length, about 1.2-1.7 m. Of the candidate units (m, cm, mm, inch and the CMU
  unit 1/0.45 inch = 0.056444 m) the one that puts that length nearest 1.45 m (in log scale) wins.
  The candidates are at least a factor 2.2 apart, so a human skeleton is never ambiguous.
  ``unit_m=`` overrides the decision.
- Heading. The actor's left is the average over the clip of the horizontal shoulder and hip
  vectors (left minus right). The clip is turned about +Y so that this is +X; with +Y up that makes
  the actor face +Z. The first kept frame's mid-hip is moved to X = Z = 0.
- Floor. The end-effectors of the feet are the ankles (``lFoot``/``LeftFoot``), which stand above
  the floor: the planted ankle (the 5th percentile of the lower ankle's height over the clip, a
  percentile so one odd frame does not move the floor) is put at ``PLANTED_ANKLE_FRACTION`` of the
  actor's median head height above it, so Y = 0 is the floor (about 7.5 cm below the ankle of a
  1.4 m head: the default character's proportion, 0.08 m under a 1.47 m ankle-to-head height).
- Glitches. Leading frames are dropped until the first frame from which every end-effector moves
  slower than ``max_speed`` (8 m/s) for ``settle_frames`` steps in a row.
- Position channels add to the joint's OFFSET (the root's OFFSET is zero in every clip we read).
"""
from __future__ import annotations

import difflib
import re
from dataclasses import dataclass, field, replace

import numpy as np

from motion.body.model import EFFECTORS, LIMB_BASES, LIMB_MIDDLES, LIMBS, Character, limb_bases
from motion.body.scaling import estimate_actor_head_height
from motion.formats.keypoints import HEAD_POINTS, KeypointTracks, keypoint_tracks

_CHANNEL_NAMES = {
    "xposition": "Xposition", "yposition": "Yposition", "zposition": "Zposition",
    "xrotation": "Xrotation", "yrotation": "Yrotation", "zrotation": "Zrotation",
}

# The 13 joints the pipeline reads, by role: the five end-effectors, the limb bases (shoulder and
# hip joints) and the middles (elbow and knee joints), in the names of motion.body.model.
ROLES = EFFECTORS + LIMB_BASES + LIMB_MIDDLES
# The whole body's head points, where a rig has joints for them (few do: most have only a head
# joint); found by these names whatever the case, separators and prefix, or named with joints=.
HEAD_POINT_JOINTS = {
    "Nose": ("Nose",),
    **{f"{side}Ear": (f"{side}Ear", f"{s}Ear", f"{s.upper()}_Ear", f"ear_{s}", f"Ear_{s.upper()}")
       for side, s in (("Left", "l"), ("Right", "r"))},
}
# ``joints=`` also accepts the keys of EffectorTracks.joint_names for the bases and middles.
_ROLE_ALIASES = {**{f"{l}.base": b for l, b in zip(LIMBS, LIMB_BASES)},
                 **{f"{l}.middle": m for l, m in zip(LIMBS, LIMB_MIDDLES)}}


@dataclass(frozen=True)
class RigNaming:
    """One family of skeleton names: a template per body part, ``{s}`` standing for the side token.

    Several templates for one part are alternatives within the family (Unreal ``thigh_l``,
    Bandai-Namco ``UpperLeg_L``).
    """

    name: str
    sides: tuple[str, str]            # the side token for left, right
    parts: dict                       # part -> templates; parts: head hand foot shoulder hip elbow knee

    def candidates(self, role: str) -> tuple[str, ...]:
        if role == "Head":
            return self.parts["head"]
        side = self.sides[0] if role.startswith("Left") else self.sides[1]
        part = {"Hand": "hand", "Foot": "foot", "Shoulder": "shoulder", "Hip": "hip", "Elbow": "elbow",
                "Knee": "knee"}[role.removeprefix("Left").removeprefix("Right")]
        return tuple(t.format(s=side) for t in self.parts[part])


# Tried in this order; the first family that names all 13 joints wins. The order matters where two
# families share a name for different joints: HumanIK's ``LeftShoulder`` is the clavicle (its
# shoulder joint is ``LeftArm``), the anatomical family's is the shoulder joint, so HumanIK goes
# first; SMPL's ``L_Hand``/``L_Foot`` are the fingers and toes, its wrist and ankle ``L_Wrist``/
# ``L_Ankle``. Hands are wrists and feet are ankles in every family (CONVENTIONS.md).
RIG_NAMINGS = (
    RigNaming("CMU/Daz", ("l", "r"), {
        "head": ("head",), "hand": ("{s}Hand",), "foot": ("{s}Foot",), "shoulder": ("{s}Shldr",),
        "elbow": ("{s}ForeArm",), "hip": ("{s}Thigh",), "knee": ("{s}Shin",)}),
    RigNaming("MotionBuilder/HumanIK/Mixamo", ("Left", "Right"), {
        "head": ("Head",), "hand": ("{s}Hand",), "foot": ("{s}Foot",), "shoulder": ("{s}Arm",),
        "elbow": ("{s}ForeArm",), "hip": ("{s}UpLeg",), "knee": ("{s}Leg",)}),
    RigNaming("Unreal/Bandai-Namco/Blender", ("l", "r"), {
        "head": ("head",), "hand": ("hand_{s}",), "foot": ("foot_{s}",),
        "shoulder": ("upperarm_{s}",), "elbow": ("lowerarm_{s}", "forearm_{s}"),
        "hip": ("thigh_{s}", "upperleg_{s}"), "knee": ("calf_{s}", "lowerleg_{s}", "shin_{s}")}),
    RigNaming("Unity/VRM humanoid", ("Left", "Right"), {
        "head": ("Head",), "hand": ("{s}Hand",), "foot": ("{s}Foot",), "shoulder": ("{s}UpperArm",),
        "elbow": ("{s}LowerArm",), "hip": ("{s}UpperLeg",), "knee": ("{s}LowerLeg",)}),
    RigNaming("SMPL", ("L", "R"), {
        "head": ("Head",), "hand": ("{s}_Wrist",), "foot": ("{s}_Ankle",), "shoulder": ("{s}_Shoulder",),
        "elbow": ("{s}_Elbow",), "hip": ("{s}_Hip",), "knee": ("{s}_Knee",)}),
    RigNaming("anatomical (this project's own BVH)", ("Left", "Right"), {
        "head": ("Head",), "hand": ("{s}Hand", "{s}Wrist"), "foot": ("{s}Foot", "{s}Ankle"),
        "shoulder": ("{s}Shoulder",), "elbow": ("{s}Elbow",), "hip": ("{s}Hip",), "knee": ("{s}Knee",)}),
)

# Candidate units of a BVH file, metres per file unit.
UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.0254 / 0.45}
_ANKLE_TO_HEAD_M = 1.45
# Height of a planted ankle above the floor, as a fraction of the head's height above the ankle.
PLANTED_ANKLE_FRACTION = 0.08 / 1.47


class BvhError(ValueError):
    """A BVH text that cannot be read; the message names the source, the line and the problem."""


@dataclass(frozen=True)
class BvhClip:
    """A parsed BVH clip: the joint tree (parents before children) and the motion channels."""

    source: str
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]          # index of the parent joint, -1 for the root
    offsets: np.ndarray               # (J, 3) file units
    channels: tuple[tuple[str, ...], ...]  # per joint, canonical names in file order
    channel_start: tuple[int, ...]    # per joint, first column of its channels in ``motion``
    end_sites: dict                   # joint index -> (3,) End Site offset
    frame_time: float                 # seconds
    motion: np.ndarray                # (N, C) channel values, rotations in degrees

    @property
    def n_frames(self) -> int:
        return self.motion.shape[0]

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise BvhError(f"{self.source}: no joint named {name!r}") from None


class _Tokens:
    """Whitespace tokens of the HIERARCHY section with their 1-based line numbers."""

    def __init__(self, lines: list[str], source: str):
        self.source = source
        self.items: list[tuple[str, int]] = []
        self.pos = 0
        self.end_line = 0
        for i, line in enumerate(lines):
            for tok in line.split():
                self.items.append((tok, i + 1))

    def error(self, line: int, what: str) -> BvhError:
        return BvhError(f"{self.source}, line {line}: {what}")

    def peek(self) -> tuple[str, int]:
        if self.pos >= len(self.items):
            last = self.items[-1][1] if self.items else 1
            raise self.error(last, "file ends inside the HIERARCHY section")
        return self.items[self.pos]

    def take(self, expected: str | None = None) -> tuple[str, int]:
        tok, line = self.peek()
        if expected is not None and tok != expected:
            raise self.error(line, f"expected {expected!r}, found {tok!r}")
        self.pos += 1
        return tok, line

    def number(self, what: str) -> float:
        tok, line = self.take()
        try:
            value = float(tok)
        except ValueError:
            raise self.error(line, f"{what}: {tok!r} is not a number") from None
        if not np.isfinite(value):
            raise self.error(line, f"{what}: {tok!r} is not a finite number")
        return value


def _split_sections(text: str, source: str) -> tuple[list[str], int]:
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.strip() == "MOTION":
            return lines, i
    raise BvhError(f"{source}, line {len(lines)}: no MOTION section")


def parse_bvh(text: str, source: str = "<bvh>") -> BvhClip:
    """Parse BVH text: joint tree, offsets, per-joint channel orders, frame time and motion."""
    if not isinstance(text, str):
        raise BvhError(f"{source}: expected BVH text, got {type(text).__name__}")
    lines, motion_at = _split_sections(text, source)
    toks = _Tokens(lines[:motion_at], source)
    tok, line = toks.take() if toks.items else ("", 1)
    if tok != "HIERARCHY":
        raise toks.error(line, f"expected 'HIERARCHY' at the start, found {tok!r}")

    names: list[str] = []
    parents: list[int] = []
    offsets: list[tuple[float, float, float]] = []
    channels: list[tuple[str, ...]] = []
    end_sites: dict[int, np.ndarray] = {}

    def offset(what: str) -> tuple[float, float, float]:
        toks.take("OFFSET")
        return tuple(toks.number(f"{what} OFFSET") for _ in range(3))

    def joint(parent: int) -> None:
        name_tok, name_line = toks.take()
        if name_tok in ("{", "}"):
            raise toks.error(name_line, "joint without a name")
        if name_tok in names:
            raise toks.error(name_line, f"joint name {name_tok!r} used twice")
        index = len(names)
        names.append(name_tok)
        parents.append(parent)
        toks.take("{")
        offsets.append(offset(f"joint {name_tok!r}"))
        chan: tuple[str, ...] = ()
        if toks.peek()[0] == "CHANNELS":
            _, cline = toks.take()
            count_tok, count_line = toks.take()
            if not count_tok.isdigit():
                raise toks.error(count_line, f"joint {name_tok!r}: channel count {count_tok!r} is not a whole number")
            count = int(count_tok)
            found = []
            for k in range(count):
                ctok, cl = toks.take()
                canon = _CHANNEL_NAMES.get(ctok.lower())
                if canon is None:
                    raise toks.error(cl, f"joint {name_tok!r}: CHANNELS {count} (line {cline}) lists only {k} "
                                         f"channel name(s); {ctok!r} is not a channel")
                if canon in found:
                    raise toks.error(cl, f"joint {name_tok!r}: channel {canon} listed twice")
                found.append(canon)
            nxt, nl = toks.peek()
            if nxt.lower() in _CHANNEL_NAMES:
                raise toks.error(nl, f"joint {name_tok!r}: more channel names than CHANNELS {count} declares")
            chan = tuple(found)
        channels.append(chan)
        while True:
            tok, tline = toks.take()
            if tok == "}":
                return
            if tok == "JOINT":
                joint(index)
            elif tok == "End":
                toks.take("Site")
                toks.take("{")
                end_sites[index] = np.array(offset(f"End Site of {name_tok!r}"))
                toks.take("}")
            else:
                raise toks.error(tline, f"inside joint {name_tok!r}: expected JOINT, End Site or '}}', found {tok!r}")

    toks.take("ROOT")
    joint(-1)
    if toks.pos < len(toks.items):
        tok, line = toks.items[toks.pos]
        raise toks.error(line, f"unexpected {tok!r} after the root joint (only one ROOT is supported)")

    starts, c = [], 0
    for chan in channels:
        starts.append(c)
        c += len(chan)
    n_channels = c

    # MOTION header: "Frames: N" (tab or spaces) and "Frame Time: t".
    header: dict[str, tuple[str, int]] = {}
    i = motion_at + 1
    while len(header) < 2:
        if i >= len(lines):
            raise BvhError(f"{source}, line {len(lines)}: file ends before 'Frames:' and 'Frame Time:'")
        raw = lines[i].strip()
        i += 1
        if not raw:
            continue
        if raw.startswith("Frames:"):
            header["frames"] = (raw[len("Frames:"):].strip(), i)
        elif raw.startswith("Frame Time:"):
            header["frame_time"] = (raw[len("Frame Time:"):].strip(), i)
        else:
            raise BvhError(f"{source}, line {i}: expected 'Frames:' or 'Frame Time:', found {raw[:40]!r}")
    ftok, fline = header["frames"]
    if not ftok.isdigit():
        raise BvhError(f"{source}, line {fline}: frame count {ftok!r} is not a whole number")
    n_frames = int(ftok)
    ttok, tline = header["frame_time"]
    try:
        frame_time = float(ttok)
    except ValueError:
        raise BvhError(f"{source}, line {tline}: frame time {ttok!r} is not a number") from None
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise BvhError(f"{source}, line {tline}: frame time must be positive, got {ttok!r}")

    motion = np.empty((n_frames, n_channels))
    k = 0
    while k < n_frames:
        if i >= len(lines):
            raise BvhError(f"{source}, line {len(lines)}: file ends after {k} of the {n_frames} frames "
                           f"that 'Frames:' (line {fline}) declares (truncated file?)")
        raw = lines[i]
        i += 1
        values = raw.split()
        if not values:
            continue
        if len(values) != n_channels:
            raise BvhError(f"{source}, line {i}: frame {k} has {len(values)} values, the hierarchy declares "
                           f"{n_channels} channels")
        try:
            motion[k] = np.array(values, dtype=np.float64)
        except ValueError:
            for col, v in enumerate(values):
                try:
                    float(v)
                except ValueError:
                    raise BvhError(f"{source}, line {i}, value {col + 1} (channel "
                                   f"{_channel_label(col, names, channels, starts)}): {v!r} is not a number") from None
            raise
        if not np.all(np.isfinite(motion[k])):
            col = int(np.flatnonzero(~np.isfinite(motion[k]))[0])
            raise BvhError(f"{source}, line {i}, value {col + 1}: {values[col]!r} is not a finite number")
        k += 1
    for j in range(i, len(lines)):
        if lines[j].strip():
            raise BvhError(f"{source}, line {j + 1}: more frame lines than the {n_frames} that 'Frames:' "
                           f"(line {fline}) declares")

    return BvhClip(source=source, joint_names=tuple(names), parents=tuple(parents),
                   offsets=np.array(offsets, dtype=np.float64).reshape(-1, 3), channels=tuple(channels),
                   channel_start=tuple(starts), end_sites=end_sites, frame_time=frame_time, motion=motion)


def _channel_label(col: int, names, channels, starts) -> str:
    for j, (chan, s) in enumerate(zip(channels, starts)):
        if s <= col < s + len(chan):
            return f"{names[j]}.{chan[col - s]}"
    return "?"


def _axis_rotation(axis: str, deg: np.ndarray) -> np.ndarray:
    """(N,) degrees -> (N, 3, 3) rotation matrices about a principal axis (column vectors)."""
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    if axis == "X":
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == "Y":
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def bvh_world_positions(clip: BvhClip, joint_names) -> np.ndarray:
    """World positions (N, J, 3) in file units of the named joints, by FK over the whole clip.

    Each joint's local transform is translate(OFFSET + its position channels) then its rotation
    channels composed in the joint's own file order (R = R_first · R_second · R_third), the BVH
    convention.
    """
    wanted = [clip.index(n) for n in joint_names]
    # Only the ancestors of the wanted joints need evaluating.
    needed = set()
    for j in wanted:
        while j >= 0 and j not in needed:
            needed.add(j)
            j = clip.parents[j]
    n = clip.n_frames
    world_r: dict[int, np.ndarray] = {}
    world_p: dict[int, np.ndarray] = {}
    for j in sorted(needed):  # parents precede children in file order
        local_p = np.broadcast_to(clip.offsets[j], (n, 3)).copy()
        local_r = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        s = clip.channel_start[j]
        for k, ch in enumerate(clip.channels[j]):
            values = clip.motion[:, s + k]
            axis = ch[0]
            if ch.endswith("position"):
                local_p[:, "XYZ".index(axis)] += values
            else:
                local_r = local_r @ _axis_rotation(axis, values)
        p = clip.parents[j]
        if p < 0:
            world_r[j], world_p[j] = local_r, local_p
        else:
            world_r[j] = world_r[p] @ local_r
            world_p[j] = world_p[p] + np.einsum("nij,nj->ni", world_r[p], local_p)
    return np.stack([world_p[j] for j in wanted], axis=1)


@dataclass(frozen=True)
class EffectorTracks:
    """A clip's end-effectors in the conventions' world frame (metres), glitched frames dropped."""

    source: str
    times: np.ndarray          # (N,) seconds from the first kept frame
    positions: np.ndarray      # (N, 5, 3) in EFFECTORS order
    bases: np.ndarray          # (N, 4, 3) the actor's shoulders and hips in LIMBS order
    middles: np.ndarray        # (N, 4, 3) the actor's elbows and knees in LIMBS order
    fps: float
    joint_names: dict          # role -> BVH joint name used ("Head", "LeftArm.base", "LeftArm.middle", ...)
    unit_m: float              # metres per file unit
    first_frame: int           # index in the clip of the first kept frame (glitched frames before it)
    head_points: dict = field(default_factory=dict)  # "Nose"/"LeftEar"/"RightEar" -> (N, 3), where the rig has them

    @property
    def n_frames(self) -> int:
        return self.times.shape[0]

    def keypoints(self) -> KeypointTracks:
        """Every point the clip gives, as the whole body's named points: the five end-effectors, the
        shoulders, elbows, hips and knees (the limb bases and middles) and the head points the rig has;
        the notes say which head points it lacks."""
        points = dict(zip(EFFECTORS, np.moveaxis(self.positions, 1, 0)))
        points.update(zip(LIMB_BASES, np.moveaxis(self.bases, 1, 0)))
        points.update(zip(LIMB_MIDDLES, np.moveaxis(self.middles, 1, 0)))
        points.update(self.head_points)
        lack = [p for p in HEAD_POINTS if p not in self.head_points]
        notes = [f"{self.source}: the rig has no joint for {', '.join(lack)} (its head is the one joint "
                 f"{self.joint_names['Head']!r}); the keypoints carry the other {len(points)} points"] if lack else []
        names = tuple(points)
        return keypoint_tracks(self.source, self.times, names, np.stack([points[n] for n in names], axis=1),
                               notes=notes)


_SEPARATORS = ":|_.- "


def _key(name: str) -> str:
    """A name compared whatever its case and separators: ``Hand_L``, ``hand.l`` and ``handL`` agree."""
    return re.sub(f"[{re.escape(_SEPARATORS)}]", "", name).lower()


def _tails(name: str) -> list[tuple[int, str]]:
    """(rank, key) of the name without each possible prefix: rank 0 the name after any namespace
    (``mixamorig:``, ``Armature|``), rank 1 what follows a separator, a digit or a lower-to-upper
    case step (``Character1_LeftHand``, ``Bip01Head``, ``rigLeftHand``)."""
    bare = re.split(r"[:|]", name)[-1]
    out = [(0, _key(bare))]
    for k in range(1, len(bare)):
        a, b = bare[k - 1], bare[k]
        if a in _SEPARATORS or (a.isdigit() and not b.isdigit()) or (a.islower() and b.isupper()):
            tail = _key(bare[k:])
            if tail:
                out.append((1, tail))
    return out


def _match(tails: dict, candidates: tuple[str, ...]) -> list[str]:
    """The joints whose name (or a prefix-free tail of it) is one of the candidates, at the best rank."""
    keys = {_key(c) for c in candidates}
    best, found = 2, []
    for joint, ts in tails.items():
        rank = min((r for r, t in ts if t in keys), default=2)
        if rank < best:
            best, found = rank, [joint]
        elif rank == best and rank < 2:
            found.append(joint)
    return found


def parse_joint_map(text: str, where: str = "joints") -> dict:
    """``"LeftHand=wrist_L,RightHand=wrist_R"`` -> {role: joint name}; roles are ``ROLES`` (or the
    ``LeftArm.base`` style keys of EffectorTracks.joint_names) and the head points (``Nose``,
    ``LeftEar``, ``RightEar``). ``where`` names the field in errors."""
    out: dict[str, str] = {}
    for item in (text or "").split(","):
        item = item.strip()
        if not item:
            continue
        role, eq, joint = (x.strip() for x in item.partition("="))
        role = _ROLE_ALIASES.get(role, role)
        if not eq or not role or not joint:
            raise BvhError(f"{where}: {item!r} is not ROLE=JOINT (e.g. LeftHand=hand_l)")
        if role not in ROLES + HEAD_POINTS:
            raise BvhError(f"{where}: {role!r} is not a role; the roles are {', '.join(ROLES + HEAD_POINTS)}")
        if role in out:
            raise BvhError(f"{where}: {role} is given twice")
        out[role] = joint
    return out


def _joint_list(clip: BvhClip) -> str:
    return ", ".join(clip.joint_names)


def find_joints(clip: BvhClip, joints: dict | None = None, source: str | None = None,
                where: str = "joints") -> dict:
    """The clip's joint for each of ``ROLES``: {role: joint name}.

    ``joints`` (role -> name, from :func:`parse_joint_map`) names any of them outright; a name not
    in the file is an error naming the file, the field and the joint (a case-insensitive match is
    accepted when it is the only one). The rest are found by name in the first of ``RIG_NAMINGS``
    that names them all, whatever the case and whatever prefix the names carry. Each limb's joints
    must form a chain (base above middle above end-effector). No family naming them all is an
    error listing the joints the file has.
    """
    source = clip.source if source is None else source
    found: dict[str, str] = {}
    for role, name in (joints or {}).items():
        role = _ROLE_ALIASES.get(role, role)
        if role in HEAD_POINTS:
            continue  # find_head_points
        if role not in ROLES:
            raise BvhError(f"{source}: {where}: {role!r} is not a role; the roles are {', '.join(ROLES)}")
        found[role] = _named_joint(clip, role, name, source, where)
    rest = [r for r in ROLES if r not in found]
    if rest:
        tails = {j: _tails(j) for j in clip.joint_names}
        nearest = None
        for naming in RIG_NAMINGS:
            picked, missing, ambiguous = {}, [], []
            for role in rest:
                hits = _match(tails, naming.candidates(role))
                if len(hits) == 1:
                    picked[role] = hits[0]
                elif hits:
                    ambiguous.append(f"{role} ({' or '.join(hits)})")
                else:
                    missing.append(f"{role} ({' or '.join(naming.candidates(role))})")
            if not missing and not ambiguous:
                found.update(picked)
                break
            if nearest is None or len(missing) + len(ambiguous) < nearest[0]:
                nearest = (len(missing) + len(ambiguous), naming.name, missing, ambiguous)
        else:
            _, name, missing, ambiguous = nearest
            what = "; ".join(x for x in (f"no joint for {', '.join(missing)}" if missing else "",
                                         f"more than one joint for {', '.join(ambiguous)}" if ambiguous else "")
                             if x)
            raise BvhError(f"{source}: unknown rig: no known naming ({', '.join(n.name for n in RIG_NAMINGS)}) "
                           f"names all of {', '.join(ROLES)}; nearest {name}: {what}. The file's joints: "
                           f"{_joint_list(clip)}. Name the joints with {where}=ROLE=JOINT,... "
                           f"(e.g. LeftHand=NAME,RightHand=NAME)")
    _check_chains(clip, found, source, where)
    return {r: found[r] for r in ROLES}


def _named_joint(clip: BvhClip, role: str, name: str, source: str, where: str) -> str:
    """The clip's joint ``name`` (a case-insensitive match when it is the only one), else an error."""
    if name in clip.joint_names:
        return name
    folded = [j for j in clip.joint_names if j.lower() == name.lower()]
    if len(folded) == 1:
        return folded[0]
    lower = {j.lower(): j for j in clip.joint_names}
    near = [lower[j] for j in difflib.get_close_matches(name.lower(), list(lower), n=3, cutoff=0.5)]
    hint = f" (did you mean {' or '.join(near)}?)" if near else ""
    raise BvhError(f"{source}: {where}: {role}={name}: the file has no joint {name!r}{hint}; "
                   f"its joints: {_joint_list(clip)}")


def find_head_points(clip: BvhClip, joints: dict | None = None, source: str | None = None,
                     where: str = "joints") -> dict:
    """The clip's joints for the head points it has: {point: joint name}, in HEAD_POINTS order.

    ``joints`` may name them (``Nose=nose``); the others are found by the names of
    ``HEAD_POINT_JOINTS`` (case, separators and prefixes as :func:`find_joints`), and a point
    with no joint, or more than one, is left out: most rigs have only a head joint.
    """
    source = clip.source if source is None else source
    named = {r: n for r, n in (joints or {}).items() if r in HEAD_POINTS}
    tails = {j: _tails(j) for j in clip.joint_names}
    out = {}
    for point in HEAD_POINTS:
        if point in named:
            out[point] = _named_joint(clip, point, named[point], source, where)
            continue
        hits = _match(tails, HEAD_POINT_JOINTS[point])
        if len(hits) == 1:
            out[point] = hits[0]
    return out


def _chain(clip: BvhClip, j: int) -> list[int]:
    """Joint j and its ancestors up to the root, by index."""
    out = []
    while j >= 0:
        out.append(j)
        j = clip.parents[j]
    return out


def _check_chains(clip: BvhClip, found: dict, source: str, where: str) -> None:
    def ancestors(name: str) -> set[str]:
        return {clip.joint_names[j] for j in _chain(clip, clip.index(name))[1:]}

    for base, mid, eff in zip(LIMB_BASES, LIMB_MIDDLES, EFFECTORS[1:]):
        up = ancestors(found[eff])
        if found[mid] not in up or found[base] not in ancestors(found[mid]):
            raise BvhError(f"{source}: {where}: {base}={found[base]}, {mid}={found[mid]}, {eff}={found[eff]} "
                           f"are not one limb (each must be an ancestor of the next in the hierarchy)")


def skeleton_unit(clip: BvhClip, foot: str, head: str) -> float:
    """Metres per file unit, decided from the ankle-to-head bone path (see the module docstring)."""
    a, b = _chain(clip, clip.index(foot)), _chain(clip, clip.index(head))
    common = next(j for j in a if j in b)
    path = [j for j in a[: a.index(common)]] + [j for j in b[: b.index(common)]]
    length = float(sum(np.linalg.norm(clip.offsets[j]) for j in path))
    if not length > 0:
        raise BvhError(f"{clip.source}: skeleton has zero size between {foot!r} and {head!r}")
    return min(UNITS_M.values(), key=lambda u: abs(np.log(length * u / _ANKLE_TO_HEAD_M)))


def _first_settled_frame(positions: np.ndarray, dt: float, max_speed: float, settle_frames: int) -> int:
    speed = np.linalg.norm(np.diff(positions, axis=0), axis=-1).max(axis=-1) / dt  # (N-1,)
    ok = speed <= max_speed
    for k in range(len(ok) - settle_frames + 1):
        if ok[k:k + settle_frames].all():
            return k
    return len(ok) + 1


def clip_effector_tracks(clip: BvhClip, source: str | None = None, *, joints: dict | None = None,
                         unit_m: float | None = None, max_speed: float = 8.0,
                         settle_frames: int = 3) -> EffectorTracks:
    """The clip's five end-effectors, limb bases and middles in metres, in the conventions' frame.

    The joints are found by :func:`find_joints` (``joints``: role -> name for any it should not
    guess), and the head points the rig has by :func:`find_head_points` (``head_points``; the whole
    body's points: :meth:`EffectorTracks.keypoints`). See the module docstring for the unit,
    heading, floor and glitch rules.
    """
    source = clip.source if source is None else source
    roles = find_joints(clip, joints, source)
    eff = [roles[r] for r in EFFECTORS]
    base = [roles[r] for r in LIMB_BASES]
    mid = [roles[r] for r in LIMB_MIDDLES]
    head_points = find_head_points(clip, joints, source)
    if unit_m is None:
        unit_m = skeleton_unit(clip, eff[3], eff[0])
    elif not (np.isfinite(unit_m) and unit_m > 0):
        raise ValueError(f"{source}: unit_m must be a positive number of metres, got {unit_m!r}")
    world = bvh_world_positions(clip, eff + base + mid + list(head_points.values())) * unit_m
    k0 = _first_settled_frame(world[:, :5], clip.frame_time, max_speed, settle_frames)
    if k0 >= clip.n_frames - 1:
        raise BvhError(f"{source}: no stretch of {settle_frames} frames in which every end-effector moves "
                       f"slower than {max_speed} m/s")
    world = world[k0:]

    # Heading: the clip-average horizontal left vector goes to +X.
    left = (world[:, 5] - world[:, 6]) + (world[:, 7] - world[:, 8])
    lx, lz = left[:, 0].mean(), left[:, 2].mean()
    if np.hypot(lx, lz) < 1e-9:
        raise BvhError(f"{source}: cannot tell the actor's left from the shoulders and hips")
    phi = np.arctan2(lz, lx)
    c, s = np.cos(phi), np.sin(phi)
    rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    world = world @ rot.T
    hips0 = 0.5 * (world[0, 7] + world[0, 8])
    planted = np.percentile(np.minimum(world[:, 3, 1], world[:, 4, 1]), 5.0)
    ankle_height = PLANTED_ANKLE_FRACTION * float(np.median(world[:, 0, 1]) - planted)
    world = world - np.array([hips0[0], planted - ankle_height, hips0[2]])

    n = world.shape[0]
    names = {e: n_ for e, n_ in zip(EFFECTORS, eff)}
    names.update({f"{l}.base": n_ for l, n_ in zip(LIMBS, base)})
    names.update({f"{l}.middle": n_ for l, n_ in zip(LIMBS, mid)})
    names.update(head_points)
    return EffectorTracks(source=source, times=np.arange(n) * clip.frame_time, positions=world[:, :5].copy(),
                          bases=world[:, 5:9].copy(), middles=world[:, 9:13].copy(), fps=clip.fps,
                          joint_names=names, unit_m=float(unit_m), first_frame=int(k0),
                          head_points={p: world[:, 13 + k].copy() for k, p in enumerate(head_points)})


def fit_character_to_actor(tracks: EffectorTracks, reach_quantile: float | None = 99.5) -> Character:
    """A character with the actor's dimensions, measured over the clip.

    head_height: the actor's head height as the scaler measures it
    (:func:`motion.body.scaling.estimate_actor_head_height`, the top of Head Y's bob), so that scaling a
    clip to the character fitted to its own actor gives a scale of exactly 1 (a median or a
    standing height would differ from the scaler's estimate by a few per cent on a run or a jump,
    enough to put straight limbs out of reach); shoulder/hip half width and drop: median offsets of the
    actor's shoulders/hips from the head in the heading-aligned frame, left and right averaged
    (the model has no forward offset and no torso rotation, so the Z offset is dropped);
    segment lengths: the median bone lengths between bases, middles and end-effectors, the longer
    of left and right (the model has one length for both sides).

    The model's bases are fixed offsets from the head, so they sit a few centimetres from the
    actor's (the actor's shoulders are behind the head and turn with the torso). With
    ``reach_quantile`` set, the arms' (legs') two segments are lengthened by one common factor,
    never shortened, until that percentile of the hands' (feet's) distances from the *model's*
    bases is within reach: the character then reaches where the actor's hands and feet go
    (measured: Xia clip arms +5.6 %, legs +2.1 %; CMU clips at most +2.9 %). ``None`` keeps the
    bone lengths.
    """
    head = tracks.positions[:, 0]
    off = tracks.bases - head[:, None, :]
    seg1 = np.median(np.linalg.norm(tracks.middles - tracks.bases, axis=-1), axis=0)          # (4,)
    seg2 = np.median(np.linalg.norm(tracks.positions[:, 1:] - tracks.middles, axis=-1), axis=0)
    med = np.median(off, axis=0)                                                               # (4, 3)
    character = Character(
        head_height=estimate_actor_head_height(tracks.positions, np.isfinite(tracks.positions).all(axis=2),
                                                rate_hz=tracks.fps),
        shoulder_half_width=float(0.5 * (med[0, 0] - med[1, 0])),
        shoulder_drop=float(-0.5 * (med[0, 1] + med[1, 1])),
        hip_half_width=float(0.5 * (med[2, 0] - med[3, 0])),
        hip_drop=float(-0.5 * (med[2, 1] + med[3, 1])),
        upper_arm=float(max(seg1[0], seg1[1])),
        forearm=float(max(seg2[0], seg2[1])),
        thigh=float(max(seg1[2], seg1[3])),
        shin=float(max(seg2[2], seg2[3])),
    )
    if reach_quantile is None:
        return character
    reach = np.linalg.norm(tracks.positions[:, 1:] - limb_bases(head, character), axis=-1)  # (N, 4)
    lengths = character.limb_lengths().sum(axis=1)
    need = np.percentile(reach / lengths, reach_quantile, axis=0)
    arm, leg = max(1.0, float(need[:2].max())), max(1.0, float(need[2:].max()))
    return replace(character, upper_arm=character.upper_arm * arm, forearm=character.forearm * arm,
                   thigh=character.thigh * leg, shin=character.shin * leg)
