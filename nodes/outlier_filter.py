"""outlier_filter: marks samples far from their effector's trajectory invalid (motion.curves.outliers).

Its input is the five end-effectors (`effectors`) or K named body points (`keypoints`, a
KeypointFrame: every point filtered alike, published whole on `keypoints` and its five first on
`effectors`; nodes.common.point_inputs).

Offline (default) it detects over the whole clip at end of stream, so the result does not depend
on how the stream was cut into messages. Live it keeps a sliding window of the last `window_s`
seconds and decides a frame once it is `settle` frames behind the newest one (the samples that
would expose a burst have arrived by then: motion.curves.outliers.settle_lag_samples); detection runs
every `stride` frames and settles every frame that became due, so each frame leaves between
`settle` and `settle + stride - 1` frames late, one frame per message. `settle: 0` judges a frame
from the frames before it and itself (causal: a burst at the newest end is judged against the line
through the ones before it, graphs/live_fast.yaml).
No frame is dropped and no value filled: an outlier becomes invalid, NaN, flag OUTLIER.
Live cost: a 2 s window found the same outliers on the mocap benchmark as a 1 s one at twice the cost;
graphs/live_fast.yaml's 0.5 s window every frame (the points seen in the same frames judged together)
is ~6 ms of CPU a frame on the rendered walk (bench/RESULTS.md "Live: the Python stages' CPU per
message, stage by stage on a logged take").
"""
from __future__ import annotations

from collections import deque

import numpy as np

from bus.node import Node, main
from bus.params import Param
from msgs import EffectorFrame, Flag

from .common import (BLOCK_PARAM, POINT_OUTPUTS, ClipBuffer, point_inputs, point_names, publish_effector_blocks,
                     sanitize_effectors)


class OutlierFilter(Node):
    """Robust per-effector outlier detection, bursts included (each of K points alike: `keypoints`)."""

    type_name = "outlier_filter"
    inputs = {"effectors": EffectorFrame}
    outputs = POINT_OUTPUTS

    @classmethod
    def input_types(cls, spec=None) -> dict:
        return point_inputs(spec)
    params = {
        "max_burst": Param(int, 4, "longest run of consecutive wrong frames to catch"),
        "n_sigma": Param(float, 5.0, "threshold on residual / robust noise scale"),
        "floor_m": Param(float, 0.05, "smallest residual that can be an outlier (m)"),
        "reference_cutoff_hz": Param(float, 10.0, "smoothing of the reference trajectory"),
        "live": Param(bool, False, "decide frame by frame from a sliding window"),
        "window_s": Param(float, 1.0, "live: the window's length"),
        "stride": Param(int, 12, "live: run the detection every this many frames"),
        "settle": Param(int, -1, "live: decide a frame this many frames behind the newest (-1: max_burst + 1, "
                                 "the samples that would expose a burst come first; 0: on arrival, causal)"),
        "block": BLOCK_PARAM,
    }

    def setup(self) -> None:
        from motion.curves.outliers import settle_lag_samples

        self.buf = ClipBuffer()
        self.scale, self.source = float("nan"), ""
        self.names = None     # the K point names of a keypoints input (None: the five effectors)
        self.kw = {k: self.p[k] for k in ("max_burst", "n_sigma", "floor_m", "reference_cutoff_hz")}
        if self.p["settle"] < -1:
            raise ValueError(f"parameter settle must be -1 (max_burst + 1) or >= 0 frames, got {self.p['settle']}")
        self.settle = settle_lag_samples(self.p["max_burst"]) if self.p["settle"] < 0 else self.p["settle"]
        # live, a frame decided less than max_burst + 1 frames behind the newest (settle 0: causal) is judged
        # where the window ends, which is no end of the take: the spline's extrapolation there is held to its
        # own scale, not the line's (a wrong newest sample caught on arrival; bench/RESULTS.md "The outlier
        # filter at a take's ends")
        self.kw["ends_at_line_scale"] = not self.p["live"] or self.settle > self.p["max_burst"]
        self.stride = max(1, self.p["stride"])
        # live: the window, one entry per frame (t, positions, valid, flags, confidence)
        self.window: deque = deque()
        self.first = 0        # stream index of window[0]
        self.next_out = 0     # stream index of the next frame to publish
        self.received = 0

    def _detect(self, t, pos, valid, judged=None):
        from motion.curves.outliers import detect_outliers

        return detect_outliers(t, pos, valid, judged=judged, **self.kw)

    def on_message(self, input_name: str, msg: EffectorFrame) -> None:
        pos, valid, flags = sanitize_effectors(msg)
        self.scale, self.source, self.names = msg.scale, msg.source, point_names(msg)
        if not self.p["live"]:
            self.buf.add(stamps=msg.stamps, positions=pos, valid=valid, flags=flags, confidence=msg.confidence)
            return
        for i in range(len(msg.stamps)):
            self.window.append((float(msg.stamps[i]), pos[i], valid[i], flags[i], msg.confidence[i]))
            self.received += 1
            due = self.received - self.settle
            if due - self.next_out >= self.stride:
                self._settle(due)
            # forget frames that are published and older than the window
            while (self.first < self.next_out and len(self.window) > 1
                   and self.window[-1][0] - self.window[0][0] > self.p["window_s"]):
                self.window.popleft()
                self.first += 1

    def _settle(self, upto: int) -> None:
        """Decide and publish frames next_out .. upto-1 (stream indices) from the current window."""
        if upto <= self.next_out:
            return
        t = np.array([w[0] for w in self.window])
        pos = np.stack([w[1] for w in self.window])
        valid = np.stack([w[2] for w in self.window])
        judged = np.zeros(len(t), bool)
        judged[self.next_out - self.first:upto - self.first] = True
        # only the points seen in the frames decided are judged (live: most frames have no partner
        # frame, and judging every point of every window was a fifth of the live graph's CPU)
        mask = self._detect(t, pos, valid, judged) if valid[judged].any() else np.zeros(valid.shape, bool)
        for k in range(self.next_out - self.first, upto - self.first):
            _, p, v, f, c = self.window[k]
            bad = mask[k]
            f = f.copy()
            f[bad] = Flag.OUTLIER
            publish_effector_blocks(self, "effectors", 1, t[k:k + 1], p[None], (v & ~bad)[None], c[None], f[None],
                                    self.scale, self.source, names=self.names)
        self.next_out = upto

    def on_end(self) -> None:
        if self.p["live"]:
            self._settle(self.received)
            return
        if not len(self.buf):
            return
        t, pos, valid = self.buf.get("stamps"), self.buf.get("positions"), self.buf.get("valid")
        flags, conf = self.buf.get("flags"), self.buf.get("confidence")
        mask = self._detect(t, pos, valid)
        valid = valid & ~mask
        flags[mask] = Flag.OUTLIER
        self.log.info("%d outlier sample(s) in %d frames", int(mask.sum()), len(t))
        publish_effector_blocks(self, "effectors", self.p["block"], t, pos, valid, conf, flags, self.scale, self.source,
                                names=self.names)


if __name__ == "__main__":
    raise SystemExit(main(OutlierFilter))
