"""The message types of the graph.

`EffectorFrame` and `JointFrame` carry a block of N consecutive frames with a stamp each: live
runs send N = 1, offline runs send blocks so that per-message cost does not bound throughput.
The `stamp` of a block is the stamp of its first frame.
"""
from __future__ import annotations

from .schema import ArrayField as A
from .schema import Message
from .schema import ScalarField as S


class Flag:
    """Per-value status codes in `flags` fields (uint8), in the order stages set them."""

    OK = 0
    MISSING = 1      # not seen / not measured
    OUTLIER = 2      # outlier_filter
    LENGTH = 3       # length_check: farther than the limb can reach
    JOINT_LIMIT = 4  # limit_filter
    UNREACHABLE = 5  # ik_solver: straight limb towards an unreachable target
    CLAMPED = 6      # length_check: beyond reach by less than the noise, pulled onto the reach sphere (valid);
                     # limit_filter: a hinge a little past its range set at its end (valid)
    NAMES = {0: "ok", 1: "missing", 2: "outlier", 3: "length", 4: "joint_limit", 5: "unreachable", 6: "clamped"}


# The `character` field of EffectorFrame and JointFrame (v2): set by the scaler, passed on
# verbatim by every later stage, read by the nodes whose `character` is `auto` (issue #10).
BODY_DOC = ("the body the values are on, JSON (nodes.common.body_json): character and actor (the 9 "
            "character fields each), noise_m, retarget; '' = not known (before the scaler)")


class StereoFrame(Message):
    """One synchronised stereo pair (BGR, uint8) and, from synthetic sources, the true effectors."""

    TYPE = "StereoFrame"
    VERSION = 1
    FIELDS = (
        A("left", "uint8", ("H", "W", 3), "left image, BGR"),
        A("right", "uint8", ("H", "W", 3), "right image, BGR"),
        S("frame_index", "int", 0, "index of the pair in its recording"),
        S("source", "str", "", "where the pair comes from (camera, file, synthetic)"),
    )


class EffectorFrame(Message):
    """Five end-effector positions per frame (world frame, metres), a block of N frames."""

    TYPE = "EffectorFrame"
    VERSION = 2
    FIELDS = (
        A("stamps", "float64", ("N",), "seconds from the start of the capture"),
        A("positions", "float64", ("N", 5, 3), "Head, LeftHand, RightHand, LeftFoot, RightFoot; NaN when invalid"),
        A("valid", "bool", ("N", 5)),
        A("confidence", "float32", ("N", 5), "0..1"),
        A("flags", "uint8", ("N", 5), "Flag codes: why a value is invalid"),
        S("scale", "float", float("nan"), "actor-to-character scale applied (NaN: not scaled)"),
        S("source", "str", ""),
        S("character", "str", "", BODY_DOC),
    )


class JointFrame(Message):
    """The 15 degrees of freedom per frame (root position m, angles degrees), a block of N frames."""

    TYPE = "JointFrame"
    VERSION = 2
    FIELDS = (
        S("names", "strs", (), "the 15 column names of the conventions"),
        A("stamps", "float64", ("N",)),
        A("values", "float64", ("N", 15)),
        A("valid", "bool", ("N", 15)),
        A("flags", "uint8", ("N", 15), "Flag codes"),
        S("scale", "float", float("nan")),
        S("character", "str", "", BODY_DOC),
    )


class StereoDetections(Message):
    """Marker centres found in each view (pixels) and their reprojection error, a block of N frames."""

    TYPE = "StereoDetections"
    VERSION = 1
    FIELDS = (
        A("stamps", "float64", ("N",)),
        A("left_px", "float64", ("N", 5, 2)),
        A("right_px", "float64", ("N", 5, 2)),
        A("found_left", "bool", ("N", 5)),
        A("found_right", "bool", ("N", 5)),
        A("reprojection_error", "float64", ("N", 5), "pixels; NaN when not triangulated"),
    )


class EndOfStream(Message):
    """Sent once on each output when its stream ends; `last_seq` is the last data message's seq."""

    TYPE = "EndOfStream"
    VERSION = 1
    FIELDS = (
        S("last_seq", "int", -1),
        S("reason", "str", "done"),
    )


class CameraFrame(Message):
    """One camera's image of a synchronised capture (BGR, uint8): what a per-camera detector takes.

    The capture publishes one per camera and frame (`frame_index` pairs them across cameras), so
    a detector receives only its own camera's image."""

    TYPE = "CameraFrame"
    VERSION = 1
    FIELDS = (
        A("image", "uint8", ("H", "W", 3), "BGR"),
        S("frame_index", "int", 0, "index of the frame in its recording; the same instant in every camera"),
        S("camera", "str", "", "which camera: left, right (or a name)"),
        S("source", "str", "", "where the image comes from (device, file)"),
    )


class CameraKeypoints(Message):
    """One camera's 2D body keypoints and its five end-effectors in pixels, a block of N frames.

    `effectors_reason` / `keypoints_reason` say why a value is missing (NaN pixels): codes into
    motion.capture.pose.MISSING_REASONS (0 ok, 1 no person, 2 low confidence, 3 outside image, 4 another
    person, 5 ambiguous).

    v2: `people_*`, every person found in the image (P of them, the most central and largest first;
    motion.capture.people.PeopleDetector), which `triangulate` matches across the cameras to follow
    one actor; P = 0 (the fields left out) from a detector that follows one person, whose keypoints
    are the others' fields. With people, the others' fields are the first person's."""

    TYPE = "CameraKeypoints"
    VERSION = 2
    FIELDS = (
        A("stamps", "float64", ("N",), "seconds from the start of the capture"),
        A("frame_index", "int64", ("N",), "index of each frame in its recording"),
        S("camera", "str", "", "which camera: left, right (or a name)"),
        S("source", "str", ""),
        S("image_width", "int", 0, "pixels"),
        S("image_height", "int", 0, "pixels"),
        A("effectors_px", "float64", ("N", 5, 2), "Head, LeftHand, RightHand, LeftFoot, RightFoot (x, y); NaN missing"),
        A("effectors_conf", "float32", ("N", 5), "detector visibility 0..1"),
        A("effectors_reason", "uint8", ("N", 5), "why missing: motion.capture.pose.MISSING_REASONS"),
        S("keypoint_names", "strs", (), "the K keypoints (motion.capture.pose.KEYPOINT_NAMES)"),
        A("keypoints_px", "float64", ("N", "K", 2), "NaN missing"),
        A("keypoints_conf", "float32", ("N", "K")),
        A("keypoints_reason", "uint8", ("N", "K")),
        S("people", "bool", False, "the people_* fields say who is in view (a people detector), even none"),
        A("people_box", "float64", ("N", "P", 4), "each person's box x0, y0, x1, y1 px", optional=True),
        A("people_keypoints_px", "float64", ("N", "P", "K", 2), "NaN missing", optional=True),
        A("people_keypoints_conf", "float32", ("N", "P", "K"), optional=True),
        A("people_keypoints_reason", "uint8", ("N", "P", "K"), optional=True),
    )


class PoseDetections(Message):
    """Body keypoints in both views of each triangulated pair (what the renderer draws) and, per
    effector, why it is not triangulated (`status`: codes into motion.capture.pose.PAIR_STATUS), a block of N."""

    TYPE = "PoseDetections"
    VERSION = 1
    FIELDS = (
        A("stamps", "float64", ("N",)),
        A("frame_index", "int64", ("N",)),
        S("image_width", "int", 0, "pixels of the images the pixels refer to"),
        S("image_height", "int", 0),
        A("left_px", "float64", ("N", 5, 2), "effectors in the left view; NaN missing"),
        A("right_px", "float64", ("N", 5, 2)),
        A("found_left", "bool", ("N", 5)),
        A("found_right", "bool", ("N", 5)),
        A("reprojection_error", "float64", ("N", 5), "pixels; NaN when not triangulated"),
        A("status", "uint8", ("N", 5), "0 triangulated, else why not: motion.capture.pose.PAIR_STATUS"),
        S("keypoint_names", "strs", ()),
        A("left_keypoints_px", "float64", ("N", "K", 2)),
        A("right_keypoints_px", "float64", ("N", "K", 2)),
        A("left_keypoints_conf", "float32", ("N", "K")),
        A("right_keypoints_conf", "float32", ("N", "K")),
    )


class KeypointFrame(Message):
    """Named body points per frame (world frame, metres), a block of N frames: the five end-effectors
    first, in the conventions' order, then whichever whole-body points the input carries, in the
    conventions' order (LeftShoulder, RightShoulder, LeftElbow, RightElbow, LeftHip, RightHip,
    LeftKnee, RightKnee, Nose, LeftEar, RightEar, LeftHeel, RightHeel, LeftToe, RightToe). A stage works
    on all K, as it does on the five."""

    TYPE = "KeypointFrame"
    VERSION = 1
    FIELDS = (
        S("names", "strs", (), "the K point names: the five effectors, then the whole-body points carried"),
        A("stamps", "float64", ("N",), "seconds from the start of the capture"),
        A("positions", "float64", ("N", "K", 3), "NaN when invalid"),
        A("valid", "bool", ("N", "K")),
        A("confidence", "float32", ("N", "K"), "0..1"),
        A("flags", "uint8", ("N", "K"), "Flag codes: why a value is invalid"),
        S("scale", "float", float("nan"), "actor-to-character scale applied (NaN: not scaled)"),
        S("source", "str", ""),
        S("character", "str", "", BODY_DOC),
    )


class BodyPoseFrame(Message):
    """The full-body skeleton's pose per frame (`body: full`): the root's (Hips) position and every
    joint's rotation relative to its parent, from a T-pose rest facing +Z, a block of N frames."""

    TYPE = "BodyPoseFrame"
    VERSION = 1
    FIELDS = (
        S("joints", "strs", (), "the J joint names, parents before children (the BVH's order)"),
        A("stamps", "float64", ("N",)),
        A("root_position", "float64", ("N", 3), "Hips, world frame, metres"),
        A("rotations", "float64", ("N", "J", 3), "local rotation, degrees, as BVH's Zrotation Xrotation Yrotation"),
        A("valid", "bool", ("N", "J")),
        A("flags", "uint8", ("N", "J"), "Flag codes: why a joint is held or rejected"),
        S("body", "str", "", "the skeleton's bone lengths, JSON; '' = not known"),
    )


class ViewDetections(Message):
    """Every camera's view of each triangulated frame (PoseDetections holds the first two): per view
    the effectors and keypoints (labels after the left/right fix), why an effector is missing there,
    the triangulated effector's reprojection error in it and whether it was set aside, a block of N
    frames of V views."""

    TYPE = "ViewDetections"
    VERSION = 1
    FIELDS = (
        A("stamps", "float64", ("N",)),
        A("frame_index", "int64", ("N",)),
        S("cameras", "strs", (), "the V cameras, in the triangulation's order"),
        A("image_size", "int64", ("V", 2), "each view's width and height, px (the pixels' images)"),
        A("effectors_px", "float64", ("N", "V", 5, 2), "NaN missing"),
        A("reason", "uint8", ("N", "V", 5), "0 seen, else why missing: motion.capture.pose.MISSING_REASONS"),
        A("reprojection_error", "float64", ("N", "V", 5), "px, the triangulated effector against this view's; "
                                                          "NaN when not triangulated or the view not used"),
        A("set_aside", "bool", ("N", "V", 5), "seen but set aside: its reprojection disagreed with the others'"),
        A("status", "uint8", ("N", 5), "0 triangulated, else why not: motion.capture.pose.PAIR_STATUS"),
        S("keypoint_names", "strs", ()),
        A("keypoints_px", "float64", ("N", "V", "K", 2)),
    )


MESSAGE_TYPES = {t.TYPE: t for t in (StereoFrame, EffectorFrame, JointFrame, StereoDetections, EndOfStream,
                                     CameraFrame, CameraKeypoints, PoseDetections,
                                     KeypointFrame, BodyPoseFrame, ViewDetections)}
