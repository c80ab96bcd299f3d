"""positions_source: publishes a positions CSV (the paper's columns) or a BVH clip as EffectorFrames."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from bus.node import Node, main
from bus.params import Param
from msgs import EffectorFrame

from .common import blocks, effector_frame


def load_positions(path: str):
    """times, positions (N,5,3), valid (N,5) from a .csv or .bvh file (errors name file and line)."""
    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read ({getattr(e, 'strerror', None) or e})") from None
    if p.suffix.lower() == ".bvh":
        from motion.bvh import clip_effector_tracks, parse_bvh

        tracks = clip_effector_tracks(parse_bvh(text, str(p)), str(p))
        valid = np.isfinite(tracks.positions).all(axis=2)
        return tracks.times, tracks.positions, valid, 0
    from motion.tables import parse_positions_csv

    return parse_positions_csv(text, str(p))


class PositionsSource(Node):
    """Reads a positions CSV or BVH clip and publishes its end-effectors."""

    type_name = "positions_source"
    outputs = {"effectors": EffectorFrame}
    params = {
        "path": Param(str, "", "a positions .csv or a .bvh clip"),
        "block": Param(int, 240, "frames per message (1 = live-style, one frame a message)"),
        "speed": Param(float, 0.0, "1 = recorded timing, 0 = as fast as possible"),
    }

    def setup(self) -> None:
        if not self.p["path"]:
            raise ValueError("parameter path is not set (a .csv or .bvh file)")
        self.times, self.positions, self.valid, nonfinite = load_positions(self.p["path"])
        if nonfinite:
            self.log.warning("%s: %d cell(s) held inf; they are treated as missing", self.p["path"], nonfinite)
        self.set_total(len(self.times))
        self.log.info("%s: %d frames, %.2f s", self.p["path"], len(self.times), self.times[-1] - self.times[0])

    def run(self) -> None:
        t0: list = []
        for sl in blocks(len(self.times), self.p["block"]):
            if self.stopping:
                return
            self.pace(self.times[sl][-1] - self.times[0], self.p["speed"], t0)
            self.publish("effectors", effector_frame(self.times[sl], self.positions[sl], self.valid[sl],
                                                     source=Path(self.p["path"]).name))


if __name__ == "__main__":
    raise SystemExit(main(PositionsSource))
