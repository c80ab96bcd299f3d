"""positions_source: publishes a positions CSV, a BVH clip or a TRC marker file as EffectorFrames, and
where the file has more than the five points, all of them as KeypointFrames too.

CSV: motion.formats.tables.parse_keypoints_csv (the paper's fifteen columns, then any whole triples
of the whole-body points, `LeftShoulderX, ...`; a missing column, a column named twice, half a
triple, text in a number or a time that does not increase is an error naming file, line and column;
an empty, `nan` or `inf` cell is a missing sample, and the inf cells are counted in the log).
BVH: motion.formats.bvh (the five end-effectors, shoulders, elbows, hips and knees by FK, in metres,
turned to face +Z, the glitched leading frames dropped; the head points the rig lacks are logged);
its joints are found by name in the common rigs' namings (motion.formats.bvh.RIG_NAMINGS), and
`joints` names any others role by role (`--set source.joints=LeftHand=wrist_L,RightHand=wrist_R`;
the roles are motion.formats.bvh.ROLES and the head points). TRC: motion.formats.trc (Pose2Sim's
and OpenSim's marker names, units from the header, the up axis from the data or `up`; `joints`
names markers: `LeftKnee=r_knee+r_mknee`).

`keypoints` (KeypointFrame): names = the five effectors, then the whole-body points the file
carries in the conventions' order; published only when there are more than the five (a
five-point CSV is the seed's body: effectors only) and the graph declares the output.
`effectors` is the same in either case.

The file is read in `run()`, not `setup()`: a file that cannot be read then fails the node *after*
the graph is live, so the runtime still sends end-of-stream downstream and every other node
finishes (the error is logged with its place, and the node's exit status is 1). `block` frames
go in each message (1 = live-style); the frames are the same whatever the block.
"""
from __future__ import annotations

import time
from pathlib import Path

from bus.node import Node, main
from bus.params import Param
from motion.formats.keypoints import KeypointTracks
from msgs import EffectorFrame
from msgs.types import KeypointFrame

from .common import blocks, effector_frame, keypoint_frame


class PositionsFileError(ValueError):
    """A positions file that cannot be used (the message names the file and the place)."""


def load_points(path: str, joints: str = "", up: str = "auto") -> KeypointTracks:
    """The points of a .bvh or .trc file, or a positions CSV (any other name): the five end-effectors,
    then the whole-body points the file carries (motion.formats.keypoints), in metres, +Y up.

    ``joints``: BVH, the joint of any role the rig's naming does not give; TRC, the marker(s) of any
    point (``ROLE=JOINT,...``; ``ROLE=M1+M2`` averages two markers). ``up``: TRC only, the file's up
    axis (auto: from the data)."""
    if not path:
        raise PositionsFileError("parameter path is not set (a positions .csv, a .bvh clip or a .trc file)")
    p = Path(path)
    suffix = p.suffix.lower()
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise PositionsFileError(f"{path}: cannot read ({getattr(e, 'strerror', None) or e})") from None
    if up != "auto" and suffix != ".trc":
        raise PositionsFileError(f"{path}: parameter up is for .trc files (this file's up axis is +Y)")
    if suffix in (".bvh", ".trc"):
        from motion.formats.bvh import parse_joint_map

        mapping = parse_joint_map(joints, f"{p}: parameter joints")
        if suffix == ".trc":
            from motion.formats.trc import parse_trc, trc_keypoints

            return trc_keypoints(parse_trc(text, str(p)), mapping, up, where="joints")
        from motion.formats.bvh import clip_effector_tracks, parse_bvh

        return clip_effector_tracks(parse_bvh(text, str(p)), str(p), joints=mapping).keypoints()
    if joints:
        raise PositionsFileError(f"{path}: parameter joints names BVH joints or TRC markers, but this is a .csv file")
    from motion.formats.tables import parse_keypoints_csv

    return parse_keypoints_csv(text, str(p))


class PositionsSource(Node):
    """Reads a positions CSV, BVH clip or TRC file and publishes its end-effectors (and, where it has
    more, all its points as keypoints)."""

    type_name = "positions_source"
    outputs = {"effectors": EffectorFrame, "keypoints": KeypointFrame}
    params = {
        "path": Param(str, "", "a positions .csv, a .bvh clip or a .trc marker file"),
        "joints": Param(str, "", "BVH: ROLE=JOINT,... for joints the rig's naming does not give; TRC: "
                                 "ROLE=MARKER (or MARKER+MARKER, averaged) for markers the names do not give "
                                 "(roles: Head, LeftHand, ..., LeftShoulder, LeftHip, LeftElbow, LeftKnee, ..., "
                                 "Nose, LeftEar, RightEar)"),
        "up": Param(str, "auto", "TRC only: the file's up axis (Y, Z, -Y, ...); auto: from the data"),
        "block": Param(int, 240, "frames per message (1 = live-style, one frame a message; 0 = the whole clip)"),
        "speed": Param(float, 0.0, "1 = recorded timing, 0 = as fast as possible"),
    }

    def run(self) -> None:
        path = self.p["path"]
        points = load_points(path, self.p["joints"], self.p["up"])
        times, nonfinite = points.times, points.nonfinite
        positions, valid = points.positions[:, :5], points.valid[:, :5]
        for note in points.notes:
            self.log.info("%s", note)
        if nonfinite:
            self.log.warning("%s: %d cell(s) held inf; they are treated as missing", path, nonfinite)
        missing = int((~valid).sum())
        if missing:
            self.log.info("%s: %d of %d effector samples missing (empty, nan or inf)", path, missing, valid.size)
        if points.has_body_points:
            self.log.info("%s: keypoints %s (%d of %d body samples missing)", path, ", ".join(points.names[5:]),
                          int((~points.valid[:, 5:]).sum()), points.valid[:, 5:].size)
        self.set_total(len(times))
        self.log.info("%s: %d frames, %.2f s", path, len(times), times[-1] - times[0])
        source = Path(path).name
        # Only where the graph declares the output (bus.run and the harness declare every one): a graph
        # that does not use the keypoints does not pay for encoding them.
        keypoints = points.has_body_points and "keypoints" in self.spec.get("outputs", {})
        t0: list = []
        # The wall time of the first message, for benchmarks (bench/throughput.py reads it).
        self.log.info("first message at wall time %.6f", time.time())
        for sl in blocks(len(times), self.p["block"]):
            if self.stopping:
                return
            self.pace(times[sl][-1] - times[0], self.p["speed"], t0)
            if t0 and sl.start == 0:   # played in time: a live source, its clock shared (glass time of a stamp)
                self.share_clock(t0[0] - times[0] / self.p["speed"], self.p["speed"], None, float(times[0]))
            self.publish("effectors", effector_frame(times[sl], positions[sl], valid[sl], source=source))
            if keypoints:
                self.publish("keypoints", keypoint_frame(points.names, times[sl], points.positions[sl],
                                                         points.valid[sl], source=source))


if __name__ == "__main__":
    raise SystemExit(main(PositionsSource))
