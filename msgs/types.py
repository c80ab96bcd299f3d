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
    NAMES = {0: "ok", 1: "missing", 2: "outlier", 3: "length", 4: "joint_limit", 5: "unreachable"}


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
    VERSION = 1
    FIELDS = (
        A("stamps", "float64", ("N",), "seconds from the start of the capture"),
        A("positions", "float64", ("N", 5, 3), "Head, LeftHand, RightHand, LeftFoot, RightFoot; NaN when invalid"),
        A("valid", "bool", ("N", 5)),
        A("confidence", "float32", ("N", 5), "0..1"),
        A("flags", "uint8", ("N", 5), "Flag codes: why a value is invalid"),
        S("scale", "float", float("nan"), "actor-to-character scale applied (NaN: not scaled)"),
        S("source", "str", ""),
    )


class JointFrame(Message):
    """The 15 degrees of freedom per frame (root position m, angles degrees), a block of N frames."""

    TYPE = "JointFrame"
    VERSION = 1
    FIELDS = (
        S("names", "strs", (), "the 15 column names of the conventions"),
        A("stamps", "float64", ("N",)),
        A("values", "float64", ("N", 15)),
        A("valid", "bool", ("N", 15)),
        A("flags", "uint8", ("N", 15), "Flag codes"),
        S("scale", "float", float("nan")),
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


MESSAGE_TYPES = {t.TYPE: t for t in (StereoFrame, EffectorFrame, JointFrame, StereoDetections, EndOfStream)}
