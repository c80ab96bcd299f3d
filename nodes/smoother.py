"""smoother: a swappable position filter (baselines of the benchmark, or none = pass-through).

Offline (live=false) it buffers the clip and filters it whole at end of stream; live it filters
each block as it comes (causal filters only: none, one_euro).
"""
from __future__ import annotations

import numpy as np

from bus.node import Node, main
from bus.params import Param
from msgs import EffectorFrame

from .common import ClipBuffer, blocks, effector_frame, sanitize_effectors

METHODS = ("none", "hampel_butterworth", "one_euro", "kalman_rts", "butterworth")


def apply_method(method: str, times, positions, valid, p: dict):
    if method == "none":
        return positions, valid
    from motion import filters

    if method == "hampel_butterworth":
        pos, val = filters.hampel_filter(times, positions, valid, window=7, n_sigma=2.0)
        return filters.butterworth_zero_phase(times, pos, val, order=4, cutoff_hz=p["cutoff_hz"])
    if method == "butterworth":
        return filters.butterworth_zero_phase(times, positions, valid, order=4, cutoff_hz=p["cutoff_hz"])
    if method == "one_euro":
        return filters.one_euro_filter(times, positions, valid)
    if method == "kalman_rts":
        return filters.kalman_rts_smoother(times, positions, valid)
    raise ValueError(f"unknown method {method!r}")


class Smoother(Node):
    """Filters end-effector tracks with a named baseline method."""

    type_name = "smoother"
    inputs = {"effectors": EffectorFrame}
    outputs = {"effectors": EffectorFrame}
    params = {
        "method": Param(str, "none", "filter", METHODS),
        "cutoff_hz": Param(float, 6.0, "Butterworth cutoff"),
        "live": Param(bool, False, "filter block by block (causal methods) instead of the whole clip"),
        "block": Param(int, 240, "offline: frames per published message"),
    }

    def setup(self) -> None:
        self.buf = ClipBuffer()
        self.scale = float("nan")

    def on_message(self, input_name: str, msg: EffectorFrame) -> None:
        pos, valid, flags = sanitize_effectors(msg)
        self.scale = msg.scale
        if self.p["live"] or self.p["method"] == "none":
            out, ok = apply_method(self.p["method"], msg.stamps, pos, valid, self.p)
            self.publish("effectors", effector_frame(msg.stamps, out, ok, msg.confidence, flags, msg.scale, msg.source))
        else:
            self.buf.add(stamps=msg.stamps, positions=pos, valid=valid, flags=flags, confidence=msg.confidence)

    def on_end(self) -> None:
        if not len(self.buf):
            return
        t, pos, valid = self.buf.get("stamps"), self.buf.get("positions"), self.buf.get("valid")
        out, ok = apply_method(self.p["method"], t, pos, valid, self.p)
        flags, conf = self.buf.get("flags"), self.buf.get("confidence")
        for sl in blocks(len(t), self.p["block"]):
            self.publish("effectors", effector_frame(t[sl], out[sl], ok[sl], conf[sl], flags[sl], self.scale))


if __name__ == "__main__":
    raise SystemExit(main(Smoother))
