"""positions_source: publishes a positions CSV (the paper's columns) or a BVH clip as EffectorFrames.

CSV: motion.formats.tables.parse_positions_csv (a missing column, text in a number or a time that does
not increase is an error naming file, line and column; an empty, `nan` or `inf` cell is a missing
sample, and the inf cells are counted in the log). BVH: motion.formats.bvh (the five end-effectors by FK,
in metres, turned to face +Z, the glitched leading frames dropped); its joints are found by name in
the common rigs' namings (motion.formats.bvh.RIG_NAMINGS), and `joints` names any others role by role
(`--set source.joints=LeftHand=wrist_L,RightHand=wrist_R`; the roles are motion.formats.bvh.ROLES).

The file is read in `run()`, not `setup()`: a file that cannot be read then fails the node *after*
the graph is live, so the runtime still sends end-of-stream downstream and every other node
finishes (the error is logged with its place, and the node's exit status is 1). `block` frames
go in each message (1 = live-style); the frames are the same whatever the block.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from bus.node import Node, main
from bus.params import Param
from msgs import EffectorFrame

from .common import blocks, effector_frame


class PositionsFileError(ValueError):
    """A positions file that cannot be used (the message names the file and the place)."""


def load_positions(path: str, joints: str = ""):
    """times (N,), positions (N,5,3), valid (N,5), count of inf cells, from a .csv or .bvh file.

    ``joints``: the BVH joint of any role the rig's naming does not give (``ROLE=JOINT,...``)."""
    if not path:
        raise PositionsFileError("parameter path is not set (a positions .csv or a .bvh clip)")
    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise PositionsFileError(f"{path}: cannot read ({getattr(e, 'strerror', None) or e})") from None
    if p.suffix.lower() == ".bvh":
        from motion.formats.bvh import clip_effector_tracks, parse_bvh, parse_joint_map

        mapping = parse_joint_map(joints, f"{p}: parameter joints")
        tracks = clip_effector_tracks(parse_bvh(text, str(p)), str(p), joints=mapping)
        valid = np.isfinite(tracks.positions).all(axis=2)
        return tracks.times, tracks.positions, valid, 0
    if joints:
        raise PositionsFileError(f"{path}: parameter joints names BVH joints, but this is not a .bvh file")
    from motion.formats.tables import parse_positions_csv

    return parse_positions_csv(text, str(p))


class PositionsSource(Node):
    """Reads a positions CSV or BVH clip and publishes its end-effectors."""

    type_name = "positions_source"
    outputs = {"effectors": EffectorFrame}
    params = {
        "path": Param(str, "", "a positions .csv or a .bvh clip"),
        "joints": Param(str, "", "BVH only: ROLE=JOINT,... for joints the rig's naming does not give "
                                 "(roles: Head, LeftHand, ..., LeftShoulder, LeftHip, LeftElbow, LeftKnee, ...)"),
        "block": Param(int, 240, "frames per message (1 = live-style, one frame a message; 0 = the whole clip)"),
        "speed": Param(float, 0.0, "1 = recorded timing, 0 = as fast as possible"),
    }

    def run(self) -> None:
        path = self.p["path"]
        times, positions, valid, nonfinite = load_positions(path, self.p["joints"])
        if nonfinite:
            self.log.warning("%s: %d cell(s) held inf; they are treated as missing", path, nonfinite)
        missing = int((~valid).sum())
        if missing:
            self.log.info("%s: %d of %d effector samples missing (empty, nan or inf)", path, missing, valid.size)
        self.set_total(len(times))
        self.log.info("%s: %d frames, %.2f s", path, len(times), times[-1] - times[0])
        source = Path(path).name
        t0: list = []
        # The wall time of the first message, for benchmarks (bench/throughput.py reads it).
        self.log.info("first message at wall time %.6f", time.time())
        for sl in blocks(len(times), self.p["block"]):
            if self.stopping:
                return
            self.pace(times[sl][-1] - times[0], self.p["speed"], t0)
            self.publish("effectors", effector_frame(times[sl], positions[sl], valid[sl], source=source))


if __name__ == "__main__":
    raise SystemExit(main(PositionsSource))
