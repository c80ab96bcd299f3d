"""The character BVH against an independent parser (bvhio): its FK must equal motion.body.model's FK."""
from __future__ import annotations

import re

import bvhio
from pyglm import glm
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from motion.body.model import EFFECTORS, LIMB_BASES, LIMB_MIDDLES, Character, forward_kinematics, skeleton_points
from motion.formats.character_bvh import CharacterBvhError, format_character_bvh

TOL_M = 1e-3  # the brief's bar: 1 mm
ALL_JOINTS = EFFECTORS + LIMB_BASES + LIMB_MIDDLES
CHARACTERS = [Character(), Character(head_height=1.8, shoulder_half_width=0.21, shoulder_drop=0.16,
                                     hip_half_width=0.11, hip_drop=0.72, upper_arm=0.33, forearm=0.29,
                                     thigh=0.5, shin=0.47)]


def bvhio_world_positions(text: str, tmp_path, names=ALL_JOINTS) -> dict[str, np.ndarray]:
    """World positions (N, 3) per joint name as bvhio computes them from the BVH text."""
    path = tmp_path / "character.bvh"
    path.write_text(text)
    root = bvhio.readAsHierarchy(str(path))
    frames = bvhio.readAsBvh(str(path)).FrameCount
    joints = {n: root.filter(n, isEqual=True, caseSensitive=True) for n in names}
    for n, found in joints.items():
        assert len(found) == 1, f"joint {n} appears {len(found)} times"
    out = {n: np.empty((frames, 3)) for n in names}
    for i in range(frames):
        root.loadPose(i)
        for n in names:
            out[n][i] = np.array(joints[n][0].PositionWorld)
    return out


def assert_matches_fk(text, joints, character, tmp_path, scale=1.0):
    world = bvhio_world_positions(text, tmp_path)
    fk = forward_kinematics(joints, character)
    pts = skeleton_points(joints, character)
    for k, name in enumerate(EFFECTORS):
        err = np.abs(world[name] / scale - fk[:, k]).max()
        assert err < TOL_M, f"{name}: bvhio differs from forward_kinematics by {err * 1000:.3f} mm"
    for name in LIMB_BASES + LIMB_MIDDLES:
        err = np.abs(world[name] / scale - pts[name]).max()
        assert err < TOL_M, f"{name}: bvhio differs from skeleton_points by {err * 1000:.3f} mm"
    return world


def random_frames(rng, n):
    j = np.empty((n, 15))
    j[:, 0] = rng.uniform(-3, 3, n)
    j[:, 1] = rng.uniform(0.5, 2.0, n)
    j[:, 2] = rng.uniform(-3, 3, n)
    j[:, 3:] = rng.uniform(-180, 180, (n, 12))
    return j


def test_random_frames_with_wraparound_and_vertical_limbs(tmp_path):
    rng = np.random.default_rng(7)
    j = random_frames(rng, 120)
    theta1 = [3, 6, 9, 12]
    theta2 = [4, 7, 10, 13]
    j[:20, theta1] = rng.choice([-1, 1], (20, 4)) * rng.uniform(179.0, 180.0, (20, 4))  # θ1 at the ±180 seam
    j[20:40, theta2] = rng.choice([-1, 1], (20, 4)) * rng.uniform(89.0, 90.0, (20, 4))  # θ2 near ±90
    j[40:50, theta2] = -90.0                                                              # hanging straight down
    j[50:60, theta2] = 90.0
    for c in CHARACTERS:
        assert_matches_fk(format_character_bvh(np.arange(120) / 60.0, j, c), j, c, tmp_path)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(arrays(np.float64, (3, 12), elements=st.floats(-540, 540, allow_nan=False)),
       arrays(np.float64, (3, 3), elements=st.floats(-5, 5, allow_nan=False)))
def test_any_angles_even_beyond_180(tmp_path, angles, root):
    j = np.hstack([root, angles])
    c = CHARACTERS[0]
    assert_matches_fk(format_character_bvh(1 / 30, j, c), j, c, tmp_path)


def smooth_motion(n=150, fps=50.0):
    """A walk-like clip whose arm θ1 turns through the ±180° seam and θ2 passes -90°."""
    t = np.arange(n) / fps
    w = 2 * np.pi * 1.0
    j = np.zeros((n, 15))
    j[:, 0] = 0.02 * np.sin(w * t)
    j[:, 1] = 1.55 + 0.03 * np.cos(2 * w * t)
    j[:, 2] = 1.2 * t
    j[:, 3] = -90 + 120 * np.sin(0.5 * w * t)          # left shoulder θ1 sweeps through ±180 below
    j[:, 4] = -90 + 35 * np.sin(w * t)                 # passes straight down
    j[:, 5] = 30 + 20 * np.sin(w * t)
    j[:, 6] = 170 + 40 * t                             # right shoulder θ1 crosses 180
    j[:, 7] = -80 + 15 * np.cos(w * t)
    j[:, 8] = -(25 + 20 * np.cos(w * t))
    for base, phase in ((9, 0.0), (12, np.pi)):
        j[:, base] = -90.0
        j[:, base + 1] = -90 + 25 * np.sin(w * t + phase)
        j[:, base + 2] = -np.clip(40 * np.sin(w * t + phase + 1.0), 0, None)
    return t, j


def test_smooth_motion_matches_fk_and_channels_stay_continuous(tmp_path):
    t, j = smooth_motion()
    c = CHARACTERS[1]
    text = format_character_bvh(t, j, c)
    assert_matches_fk(text, j, c, tmp_path)
    motion = np.array([[float(v) for v in line.split()] for line in text.split("Frame Time:")[1].splitlines()[1:]])
    assert motion.shape == (len(t), 6 + 3 * 14)   # root 6 channels + 14 joints x 3
    # θ1 crosses ±180° but the written Euler curves never jump (unwrapped along time).
    assert np.abs(np.diff(motion[:, 6:], axis=0)).max() < 20.0


def test_feet_point_forward_and_hands_follow_the_forearm(tmp_path):
    t, j = smooth_motion(40)
    c = CHARACTERS[0]
    path = tmp_path / "feet.bvh"
    path.write_text(format_character_bvh(t, j, c))
    root = bvhio.readAsHierarchy(str(path))
    pts = skeleton_points(j, c)
    for i in range(0, 40, 7):
        root.loadPose(i)
        # bvhio aligns every bone with its local +Y axis (towards its child or End Site).
        for foot in ("LeftFoot", "RightFoot"):
            bone = np.array(root.filter(foot, isEqual=True)[0].RotationWorld * glm.vec3(0, 1, 0))
            assert np.allclose(bone, [0, 0, 1], atol=1e-5), f"{foot} frame {i} points {bone}, not forward"
        for hand, elbow in (("LeftHand", "LeftElbow"), ("RightHand", "RightElbow")):
            bone = np.array(root.filter(hand, isEqual=True)[0].RotationWorld * glm.vec3(0, 1, 0))
            forearm = pts[hand][i] - pts[elbow][i]
            assert np.allclose(bone, forearm / np.linalg.norm(forearm), atol=1e-5), f"{hand} frame {i}"


def test_header_and_structure_for_importers():
    t, j = smooth_motion(10, fps=30.0)
    text = format_character_bvh(t, j, Character())
    assert text.startswith("HIERARCHY\nROOT Head\n")
    assert re.search(r"^Frames: 10$", text, re.M)
    assert re.search(r"^Frame Time: 0\.0333333333$", text, re.M)
    names = re.findall(r"(?:ROOT|JOINT) (\S+)", text)
    assert set(ALL_JOINTS) <= set(names) and len(names) == len(set(names))
    # An End Site directly under each hand and foot, nowhere else.
    end_parents = re.findall(r"JOINT (\S+)\n\s*\{\n\s*OFFSET[^\n]*\n\s*CHANNELS[^\n]*\n\s*End Site", text)
    assert sorted(end_parents) == sorted(EFFECTORS[1:])
    channel_counts = [int(n) for n in re.findall(r"CHANNELS (\d+)", text)]
    values = text.split("Frame Time:")[1].splitlines()[1:]
    assert all(len(v.split()) == sum(channel_counts) for v in values)


def test_centimetres(tmp_path):
    t, j = smooth_motion(20)
    c = Character()
    text = format_character_bvh(t, j, c, units="cm")
    assert_matches_fk(text, j, c, tmp_path, scale=100.0)


def angles_from_real_clip(clip, every=6):
    """Joint frames with the statistics of real motion: a real clip's limbs projected onto the model.

    (θ1 from the azimuth of base->end, θ2 and θ3 from the segments' elevations in that plane.) The
    model cannot reproduce the clip exactly; these are simply realistic, valid joint frames.
    """
    names = {"lShldr": "lForeArm", "rShldr": "rForeArm", "lThigh": "lShin", "rThigh": "rShin"}
    ends = {"lShldr": "lHand", "rShldr": "rHand", "lThigh": "lFoot", "rThigh": "rFoot"}
    root = bvhio.readAsHierarchy(str(clip))
    frames = range(4, bvhio.readAsBvh(str(clip), loadKeyFrames=False).FrameCount, every)  # 4 glitched frames
    find = {n: root.filter(n, isEqual=True, caseSensitive=True)[0] for n in ["head", *names, *names.values(), *ends.values()]}
    rows = []
    for i in frames:
        root.loadPose(i)
        p = {n: np.array(jt.PositionWorld) * 0.01 for n, jt in find.items()}   # cm -> m
        row = list(p["head"])
        for base in ("lShldr", "rShldr", "lThigh", "rThigh"):
            d_end = p[ends[base]] - p[base]
            t1 = np.arctan2(-d_end[2], d_end[0])
            h = np.array([np.cos(t1), 0.0, -np.sin(t1)])
            d1, d2 = p[names[base]] - p[base], p[ends[base]] - p[names[base]]
            t2 = np.arctan2(d1[1], d1 @ h)
            t3 = np.arctan2(d2[1], d2 @ h) - t2
            row += list(np.degrees([t1, t2, t3]))
        rows.append(row)
    return np.array(rows)


def test_real_walk_clip(tmp_path, mocap_clips):
    clip = next(c for c in mocap_clips if c.name == "07_03.bvh")
    j = angles_from_real_clip(clip)
    assert len(j) > 50
    c = Character()
    assert_matches_fk(format_character_bvh(6 / 120, j, c), j, c, tmp_path)


@pytest.mark.parametrize("bad, message", [
    (lambda j, t: (t, j[:, :14]), r"shape \(N >= 1, 15\)"),
    (lambda j, t: (t, np.where(np.arange(15) == 7, np.nan, j)), r"frame 0, column 'R_Shoulder_Angle2'"),
    (lambda j, t: (t[::-1], j), r"times must increase"),
    (lambda j, t: (t ** 1.5, j), r"uniformly spaced frames: times\["),
    (lambda j, t: (t[:1], j[:1]), r"single frame"),
    (lambda j, t: (0.0, j), r"frame_time must be a positive"),
    (lambda j, t: (t[:-1], j), r"times must have shape \(10,\)"),
])
def test_bad_input_is_named(bad, message):
    t, j = smooth_motion(10)
    args = bad(j, t)
    with pytest.raises(CharacterBvhError, match=message):
        format_character_bvh(*args, Character())


def test_bad_units_and_character():
    t, j = smooth_motion(5)
    with pytest.raises(CharacterBvhError, match="units"):
        format_character_bvh(t, j, Character(), units="in")
    with pytest.raises(CharacterBvhError, match="Character"):
        format_character_bvh(t, j, {"head_height": 1.5})
