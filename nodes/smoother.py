"""smoother: a swappable position filter (the benchmark's baselines, or none = pass-through).

It takes the place of outlier_filter + spline_fitter in a positions graph (motion.curves.filters):
- none: the samples as they come;
- hampel_butterworth: Pose2Sim's default, a Hampel filter (window 7, 2 sigma) then a zero-phase
  Butterworth low-pass (4th order, 6 Hz), gaps up to max_gap_s filled first;
- butterworth: the Butterworth alone (the oracle of the benchmark feeds it the noisy samples with
  the known outliers removed);
- one_euro: the One Euro filter (causal);
- kalman_rts: a constant-velocity Kalman filter with a Rauch-Tung-Striebel smoother.
Offline (live=false) it buffers the clip and filters it whole at end of stream. Live it filters
frame by frame as the frames come, which only a causal method can do (none, one_euro); the One
Euro filter's state is kept across messages, so live and offline give the same output.
"""
from __future__ import annotations

import numpy as np

from bus.node import Node, main
from bus.params import Param
from msgs import EffectorFrame

from .common import BLOCK_PARAM, ClipBuffer, effector_frame, publish_effector_blocks, sanitize_effectors

METHODS = ("none", "hampel_butterworth", "one_euro", "kalman_rts", "butterworth")
CAUSAL = ("none", "one_euro")


def apply_method(method: str, times, positions, valid, p: dict):
    """(positions, valid) after the named baseline filter over a whole clip."""
    if method == "none":
        return positions, valid
    from motion.curves import filters

    if method == "hampel_butterworth":
        pos, val = filters.hampel_filter(times, positions, valid, window=p["hampel_window"], n_sigma=p["hampel_sigma"])
        return filters.butterworth_zero_phase(times, pos, val, order=p["order"], cutoff_hz=p["cutoff_hz"],
                                              max_gap_s=p["max_gap_s"])
    if method == "butterworth":
        return filters.butterworth_zero_phase(times, positions, valid, order=p["order"], cutoff_hz=p["cutoff_hz"],
                                              max_gap_s=p["max_gap_s"])
    if method == "one_euro":
        return filters.one_euro_filter(times, positions, valid)
    if method == "kalman_rts":
        return filters.kalman_rts_smoother(times, positions, valid, max_gap_s=p["max_gap_s"])
    raise ValueError(f"unknown method {method!r} (known: {list(METHODS)})")


class Smoother(Node):
    """Filters end-effector tracks with a named baseline method."""

    type_name = "smoother"
    inputs = {"effectors": EffectorFrame}
    outputs = {"effectors": EffectorFrame}
    params = {
        "method": Param(str, "none", "filter", METHODS),
        "cutoff_hz": Param(float, 6.0, "Butterworth cutoff"),
        "order": Param(int, 4, "Butterworth order of the forward-backward pass"),
        "hampel_window": Param(int, 7, "Hampel window (samples)"),
        "hampel_sigma": Param(float, 2.0, "Hampel threshold (robust sigmas)"),
        "max_gap_s": Param(float, 0.25, "longest gap the Butterworth and Kalman methods fill"),
        "live": Param(bool, False, "filter frame by frame (causal methods only: none, one_euro)"),
        "block": BLOCK_PARAM,
    }

    def setup(self) -> None:
        if self.p["live"] and self.p["method"] not in CAUSAL:
            raise ValueError(f"method {self.p['method']!r} looks at future samples; live needs one of {list(CAUSAL)}")
        self.buf = ClipBuffer()
        self.scale, self.source = float("nan"), ""
        self.one_euro = None
        if self.p["method"] == "one_euro":
            import inspect

            from motion.curves.filters import OneEuroFilter, one_euro_filter

            # The whole-clip function's parameters, so that live == offline.
            sig = inspect.signature(one_euro_filter).parameters
            self.one_euro = OneEuroFilter(**{k: sig[k].default for k in ("min_cutoff", "beta", "d_cutoff")})

    def on_message(self, input_name: str, msg: EffectorFrame) -> None:
        pos, valid, flags = sanitize_effectors(msg)
        self.scale, self.source = msg.scale, msg.source
        if self.p["method"] == "none":
            self.publish("effectors", effector_frame(msg.stamps, pos, valid, msg.confidence, flags, msg.scale, msg.source))
        elif self.p["live"]:  # one_euro, stateful across messages
            x = pos.reshape(len(pos), 15)
            ok = np.repeat(valid, 3, axis=1)
            out = np.stack([self.one_euro.step(float(msg.stamps[i]), x[i], ok[i]) for i in range(len(x))])
            self.publish("effectors", effector_frame(msg.stamps, out.reshape(-1, 5, 3), valid, msg.confidence, flags,
                                                     msg.scale, msg.source))
        else:
            self.buf.add(stamps=msg.stamps, positions=pos, valid=valid, flags=flags, confidence=msg.confidence)

    def on_end(self) -> None:
        if not len(self.buf):
            return
        t, pos, valid = self.buf.get("stamps"), self.buf.get("positions"), self.buf.get("valid")
        out, ok = apply_method(self.p["method"], t, pos, valid, self.p)
        flags, conf = self.buf.get("flags"), self.buf.get("confidence")
        publish_effector_blocks(self, "effectors", self.p["block"], t, out, ok, conf, flags, self.scale, self.source)


if __name__ == "__main__":
    raise SystemExit(main(Smoother))
