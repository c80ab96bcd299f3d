"""outlier_filter: marks samples far from their effector's trajectory invalid (motion.outliers).

Offline (default) it detects over the whole clip at end of stream; live it decides each frame
once it is `settle` frames behind the newest one, from a sliding window of `window_s` seconds.
No frame is dropped and no value filled: an outlier becomes invalid, NaN, flag OUTLIER.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from bus.node import Node, main
from bus.params import Param
from msgs import EffectorFrame, Flag

from .common import ClipBuffer, blocks, effector_frame, sanitize_effectors


class OutlierFilter(Node):
    """Robust per-effector outlier detection, bursts included."""

    type_name = "outlier_filter"
    inputs = {"effectors": EffectorFrame}
    outputs = {"effectors": EffectorFrame}
    params = {
        "max_burst": Param(int, 4, "longest run of consecutive wrong frames to catch"),
        "n_sigma": Param(float, 5.0, "threshold on residual / robust noise scale"),
        "floor_m": Param(float, 0.05, "smallest residual that can be an outlier (m)"),
        "reference_cutoff_hz": Param(float, 10.0, "smoothing of the reference trajectory"),
        "live": Param(bool, False, "decide frame by frame from a sliding window"),
        "window_s": Param(float, 2.0, "live: the window's length"),
        "block": Param(int, 240, "offline: frames per published message"),
    }

    def setup(self) -> None:
        self.buf = ClipBuffer()
        self.window: deque = deque()
        self.scale = float("nan")
        self.source = ""
        self.kw = {k: self.p[k] for k in ("max_burst", "n_sigma", "floor_m", "reference_cutoff_hz")}
        from motion.outliers import settle_lag_samples

        self.settle = settle_lag_samples(self.p["max_burst"])

    def _detect(self, t, pos, valid):
        from motion.outliers import detect_outliers

        return detect_outliers(t, pos, valid, **self.kw)

    def on_message(self, input_name: str, msg: EffectorFrame) -> None:
        pos, valid, flags = sanitize_effectors(msg)
        self.scale, self.source = msg.scale, msg.source
        if not self.p["live"]:
            self.buf.add(stamps=msg.stamps, positions=pos, valid=valid, flags=flags, confidence=msg.confidence)
            return
        for i in range(len(msg.stamps)):
            self.window.append((msg.stamps[i], pos[i], valid[i], flags[i], msg.confidence[i]))
            if len(self.window) > self.settle:
                self._emit_live(len(self.window) - 1 - self.settle)
        span = self.p["window_s"]
        while self.window and self.window[-1][0] - self.window[0][0] > span and len(self.window) > self.settle + 1:
            self.window.popleft()

    def _emit_live(self, k: int) -> None:
        t = np.array([w[0] for w in self.window])
        pos = np.stack([w[1] for w in self.window])
        valid = np.stack([w[2] for w in self.window])
        mask = self._detect(t, pos, valid) if len(t) >= 8 else np.zeros_like(valid)
        _, p, v, f, c = self.window[k]
        v, f, p = v & ~mask[k], f.copy(), p.copy()
        f[mask[k]] = Flag.OUTLIER
        p[~v] = np.nan
        self.publish("effectors", effector_frame(t[k:k + 1], p[None], v[None], c[None], f[None], self.scale,
                                                 self.source))

    def on_end(self) -> None:
        if self.p["live"]:
            n = len(self.window)
            for k in range(max(0, n - self.settle), n):
                self._emit_live(k)
            return
        if not len(self.buf):
            return
        t, pos, valid = self.buf.get("stamps"), self.buf.get("positions"), self.buf.get("valid")
        flags, conf = self.buf.get("flags"), self.buf.get("confidence")
        mask = self._detect(t, pos, valid)
        valid = valid & ~mask
        flags[mask] = Flag.OUTLIER
        self.log.info("%d outlier sample(s) in %d frames", int(mask.sum()), len(t))
        for sl in blocks(len(t), self.p["block"]):
            self.publish("effectors", effector_frame(t[sl], pos[sl], valid[sl], conf[sl], flags[sl], self.scale,
                                                     self.source))


if __name__ == "__main__":
    raise SystemExit(main(OutlierFilter))
