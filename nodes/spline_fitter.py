"""spline_fitter: cubic smoothing B-splines through the valid samples, gaps bridged (motion.curves.splines).

Offline (default) it fits the whole clip at end of stream (motion.curves.splines.fit_positions), bridging
gaps up to `max_gap_s` (each of K named body points alike with a `keypoints` input:
nodes.common.point_inputs), and evaluates the fit at the input's own times (`rate_hz` 0: one output
frame per input frame, the times the live form uses too) or on a uniform grid at `rate_hz`.
Live it runs motion.curves.splines.LaggedSplineFitter: each frame leaves `lag_s` seconds late, fitted
from the samples in [t - history_s, t + lag_s], at the input's own times, one frame per message
(`lag_frames` > 0: once that many later frames came, fitted with them; `pass_short`: a frame with too
few around it for a fit leaves as it came).

Smoothing: `cutoff_hz` > 0 fixes it by a cut-off frequency; 0 (default) chooses: offline, GCV per
effector and segment (the most accurate on the mocap clips' white noise, bench/RESULTS.md); live, 6 Hz.
graphs/video.yaml sets 4.5 Hz: a video detector's error is correlated from frame to frame and GCV
keeps it as motion (bench/RESULTS.md "Smooth without lag"), and `robust_k` 0.7: Huber weights, a
sample far off its neighbours counts less (bench/RESULTS.md "Jitter: the spline's robust weights"; offline
only: the live form is least squares); where far-off samples crowd and the weighted fit has left least
squares' (a wrong run as long as the fit's width) the samples keep weight 1 (bench/RESULTS.md "The hands:
the robust spline beside a long wrong run"). GCV in
every live window is unstable (lam jumps from window to window: on a noisy walk the output moved
up to 0.39 m from the offline fit, and did not converge as the lag grew), while a fixed lam makes
the live output converge to the offline fit of the same lam (0.3 mm at lag 0.2 s, 2 um at 0.4 s;
tests/test_positions_graph.py).
"""
from __future__ import annotations

import numpy as np

from bus.node import Node, main
from bus.params import Param
from msgs import EffectorFrame

from .common import BLOCK_PARAM, POINT_OUTPUTS, ClipBuffer, point_inputs, point_names, publish_effector_blocks, \
    sanitize_effectors


# The live form's smoothing when cutoff_hz is 0 (see the module docstring).
LIVE_CUTOFF_HZ = 6.0


class SplineFitter(Node):
    """B-spline fitting and gap filling of end-effector tracks."""

    type_name = "spline_fitter"
    inputs = {"effectors": EffectorFrame}
    outputs = POINT_OUTPUTS

    @classmethod
    def input_types(cls, spec=None) -> dict:
        return point_inputs(spec)
    params = {
        "rate_hz": Param(float, 0.0, "offline output rate; 0 = at the input's own times"),
        "cutoff_hz": Param(float, 0.0, "smoothing cut-off (Hz); 0 = GCV offline, LIVE_CUTOFF_HZ live"),
        "max_gap_s": Param(float, 0.25, "longest gap to fill; longer gaps stay invalid"),
        "robust_k": Param(float, 0.0, "offline: > 0, Huber weights per sample at this many robust sigmas "
                                      "(motion.curves.splines.robust_smoothing_spline); 0 = least squares"),
        "live": Param(bool, False, "fixed-lag fitting frame by frame"),
        "live_filter": Param(str, "spline", "live: the lagged spline or the One Euro filter", ("spline", "one_euro")),
        "lag_s": Param(float, 0.25, "live spline: output delay"),
        "lag_frames": Param(int, 0, "live spline: > 0, the output delay in frames instead of lag_s (each frame "
                                    "out once this many later frames came, fitted with them)"),
        "pass_short": Param(bool, False, "live spline: a frame too few frames around it for a fit (frames dropped) "
                                         "leaves as it came instead of invalid"),
        "min_cutoff": Param(float, 1.5, "live one_euro: cut-off at rest (Hz)"),
        "beta": Param(float, 1.0, "live one_euro: cut-off rise per m/s"),
        "d_cutoff": Param(float, 1.0, "live one_euro: the speed estimate's cut-off (Hz)"),
        "history_s": Param(float, 0.5, "live: samples kept before the output time"),
        "block": BLOCK_PARAM,
    }

    def setup(self) -> None:
        from motion.curves.filters import OneEuroFilter
        from motion.curves.splines import LaggedSplineFitter

        self.buf = ClipBuffer()
        self.scale, self.source = float("nan"), ""
        self.names = None     # the K point names of a keypoints input (None: the five effectors)
        self.character = ""   # the body description, passed on (nodes.common.body_json)
        cutoff = self.p["cutoff_hz"] or (LIVE_CUTOFF_HZ if self.p["live"] else None)
        self.smooth = {"smoothing": "gcv", "cutoff_hz": cutoff}
        self.fitter = LaggedSplineFitter(self.p["lag_s"], self.p["history_s"], max_gap_s=self.p["max_gap_s"],
                                         lag_frames=self.p["lag_frames"], pass_short=self.p["pass_short"],
                                         **self.smooth) if self.p["live"] else None
        if self.p["live"] and self.p["live_filter"] == "one_euro":
            self.fitter = _OneEuroStage(OneEuroFilter(self.p["min_cutoff"], self.p["beta"], self.p["d_cutoff"]))

    def on_message(self, input_name: str, msg: EffectorFrame) -> None:
        pos, valid, _ = sanitize_effectors(msg)
        self.scale, self.source, self.names = msg.scale, msg.source, point_names(msg)
        self.character = msg.character or self.character
        if self.fitter is None:
            self.buf.add(stamps=msg.stamps, positions=pos, valid=valid)
            return
        for i in range(len(msg.stamps)):
            self._publish_live(self.fitter.push(msg.stamps[i], pos[i].reshape(-1), np.repeat(valid[i], 3)))

    def _publish_live(self, outputs) -> None:
        for t, fitted, ok in outputs:
            ok_k = np.asarray(ok).reshape(-1, 3).all(axis=1)
            publish_effector_blocks(self, "effectors", 1, np.array([t]), fitted.reshape(1, -1, 3), ok_k[None],
                                    scale=self.scale, source=self.source, character=self.character, names=self.names)

    def on_end(self) -> None:
        if self.fitter is not None:
            self._publish_live(self.fitter.flush())
            return
        if not len(self.buf):
            return
        from motion.curves.splines import fit_positions, resample_uniform

        t, pos, valid = self.buf.get("stamps"), self.buf.get("positions"), self.buf.get("valid")
        grid = resample_uniform(t, self.p["rate_hz"]) if self.p["rate_hz"] > 0 and len(t) > 1 else t
        fitted, ok = fit_positions(t, pos, valid, grid, max_gap_s=self.p["max_gap_s"], robust_k=self.p["robust_k"],
                                   **self.smooth)
        publish_effector_blocks(self, "effectors", self.p["block"], grid, fitted, ok, scale=self.scale,
                                source=self.source, character=self.character, names=self.names)


class _OneEuroStage:
    """The One Euro filter behind the lagged spline's push/flush: each sample out as it comes."""

    def __init__(self, flt) -> None:
        self.flt = flt

    def push(self, t, values, valid):
        # a stamp that does not follow the last raises FilterError: the node logs, counts, goes on
        out = self.flt.step(float(t), values, valid)
        return [(float(t), np.nan_to_num(out), np.isfinite(out))]

    def flush(self):
        return []


if __name__ == "__main__":
    raise SystemExit(main(SplineFitter))
