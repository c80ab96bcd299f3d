"""limit_filter: rejects anatomically impossible angles, averages over fixed intervals, re-fits.

The algorithm is motion.body.limits.limit_and_refit: `apply_joint_limits` (preset `human` by default,
or the seed's Table 1 `seed`), then `average_intervals` (angles unwrapped first, wrapped after) and `refit_joint_curves`
(cubic B-splines through the interval means, bridging rejected stretches up to `max_gap_s`)
evaluated at the input's times. Outputs `joints` (the final curves) and `checked` (the input
values with the rejected ones flagged JOINT_LIMIT and invalid), which the renderer plots and the
sinks count. Offline it works on the whole clip at end of stream; live it emits each frame
`lag_s` late, computed from the frames in [t - history_s, t + lag_s] (the intervals are centred
on whole multiples of interval_s from t = 0, so windows average the same intervals as the
offline run).

The full body (`body` in, a BodyPoseFrame from ik_solver's `body: full`): the same with the full
body's per-joint limits (motion.body.full.limit_and_refit_full: FULL_BODY_LIMITS, rejected angles
re-fitted with B-splines), on `body` (the final pose) and `checked_body` (the input with the
rejected joints flagged JOINT_LIMIT and invalid); the root's position passes unchanged, so live a
frame that comes with no valid joint (ik_solver's: no pelvis to place it by) leaves with none. `preset`,
`interval_s` are the seed's (the full body's limits are its own, no interval averaging).
`nearest` (graphs/live_fast.yaml, lag_s 0: no frame after a rejected one to re-fit it from): a rejected
joint is set at the nearest rotation its range allows (motion.body.full.nearest_within_limits: a hinge
clamped or the limb bent the other way, a ball joint's swing and twist brought inside), and the joints
under one this stage changed keep the IK's world rotations, so the limb stays near its keypoints where
holding its last kept angles left it behind as the body moved on (bench/RESULTS.md "Live: a no-lag
limit stage that keeps the limb near its keypoints (issue #28)").

Why the default interval is 1/120 s, not the paper's coarser averaging: the angles come from
spline-smoothed positions already, and an interval mean is a box filter (a 50 ms box loses 4 %
of a 3 Hz swing; with 120 fps mocap it put 13-34 mm of error on *clean* clips, and it averages
across the instants where the model's elbow or knee flips side). With intervals no longer than
a frame of the input, each interval holds one sample, the re-fit passes through the kept angles
and only fills the rejected ones. Coarser intervals remain a parameter (e.g. for noisier,
unsmoothed angles).
"""
from __future__ import annotations

from collections import deque

import numpy as np

from bus.node import Node, main
from bus.params import Param
from motion.body.limits import limit_and_refit
from msgs import Flag, JointFrame
from msgs.types import BodyPoseFrame

from .common import BLOCK_PARAM, ClipBuffer, wired_inputs, blocks, joint_frame
from .ik_solver import body_pose_frame


class LimitFilter(Node):
    """Joint limits, interval averaging and B-spline re-fit of the joint curves."""

    type_name = "limit_filter"
    inputs = {"joints": JointFrame}
    outputs = {"joints": JointFrame, "checked": JointFrame, "body": BodyPoseFrame, "checked_body": BodyPoseFrame}
    params = {
        "preset": Param(str, "human", "joint-limit preset", ("human", "seed")),
        "interval_s": Param(float, 1.0 / 120.0, "averaging interval (see the module docstring)"),
        "max_gap_s": Param(float, 0.25, "longest run of rejected or missing angles the re-fit bridges"),
        "hinge_clamp_deg": Param(float, 30.0, "full body: an elbow or knee at most this far past its range is set "
                                              "at its end, the limb's reach kept (0: rejected and re-fitted)"),
        "nearest": Param(bool, False, "full body: a rejected angle the re-fit cannot bridge set at the nearest one "
                                      "its range allows, not held (a live stage with no lag; see the docstring)"),
        "live": Param(bool, False, "emit frame by frame with a fixed lag"),
        "lag_s": Param(float, 0.2, "live: output delay"),
        "history_s": Param(float, 0.5, "live: frames kept before the output time"),
        "block": BLOCK_PARAM,
    }

    @classmethod
    def input_types(cls, spec=None) -> dict:
        if "body" in wired_inputs(spec):
            return {"body": (BodyPoseFrame, True)}
        return super().input_types(spec)

    def setup(self) -> None:
        if not (np.isfinite(self.p["hinge_clamp_deg"]) and self.p["hinge_clamp_deg"] >= 0):
            raise ValueError(f"hinge_clamp_deg: expected degrees >= 0, got {self.p['hinge_clamp_deg']!r}")
        self.body_text = ""   # the full body's bone lengths, passed on verbatim (BodyPoseFrame.body)
        self.buf = ClipBuffer()
        self.window: deque = deque()
        self.last_out = -np.inf
        self.scale = float("nan")
        self.character = ""   # the body the angles are on, passed on verbatim (msgs.types.BODY_DOC)

    def on_message(self, input_name: str, msg: JointFrame) -> None:
        if isinstance(msg, BodyPoseFrame):
            self._on_body(msg)
            return
        self.scale = msg.scale
        self.character = msg.character or self.character     # the last body seen (scaler: one per take)
        values = np.array(msg.values, dtype=np.float64)
        valid = np.asarray(msg.valid, dtype=bool) & np.isfinite(values)
        flags = np.array(msg.flags)
        if not self.p["live"]:
            self.buf.add(stamps=msg.stamps, values=values, valid=valid, flags=flags)
            return
        for i in range(len(msg.stamps)):
            self.window.append((msg.stamps[i], values[i], valid[i], flags[i]))
            self._emit_due(msg.stamps[i])

    def _emit_due(self, newest: float, flush: bool = False) -> None:
        while self.window and self.window[0][0] < newest - self.p["lag_s"] - self.p["history_s"]:
            self.window.popleft()
        t_all = np.array([w[0] for w in self.window])
        todo = [t for t in (w[0] for w in self.window) if t > self.last_out
                and (flush or t <= newest - self.p["lag_s"])]
        if not todo:
            return
        values = np.stack([w[1] for w in self.window])
        valid = np.stack([w[2] for w in self.window])
        flags = np.stack([w[3] for w in self.window])
        ok, rejected, fitted, fit_ok = limit_and_refit(t_all, values, valid, self.p["preset"], self.p["interval_s"],
                                                      np.array(todo), self.p["max_gap_s"])
        idx = np.searchsorted(t_all, todo)
        f = flags[idx].copy()
        f[rejected[idx]] = Flag.JOINT_LIMIT
        for k, i in enumerate(idx):  # one frame a message, also for the tail flushed at the end
            self.publish("checked", joint_frame(t_all[i:i + 1], values[i:i + 1], ok[i:i + 1], f[k:k + 1], self.scale,
                                                 character=self.character))
            self.publish("joints", joint_frame(t_all[i:i + 1], fitted[k:k + 1], fit_ok[k:k + 1], scale=self.scale,
                                                 character=self.character))
        self.last_out = todo[-1]

    # ---- the full body -----------------------------------------------------------------------
    def _on_body(self, msg: BodyPoseFrame) -> None:
        self.body_text = msg.body or self.body_text
        rot = np.array(msg.rotations, dtype=np.float64)
        valid = np.asarray(msg.valid, dtype=bool) & np.isfinite(rot).all(axis=-1)
        arrays = {"stamps": msg.stamps, "root": np.asarray(msg.root_position, np.float64), "rotations": rot,
                  "valid": valid, "flags": np.array(msg.flags, np.uint8)}
        if not self.p["live"]:
            self.buf.add(**arrays)
            return
        for i in range(len(msg.stamps)):
            self.window.append(tuple(a[i] for a in arrays.values()))
            self._emit_body_due(float(msg.stamps[i]))

    def _publish_body(self, t, root, rot, valid, flags, sl_out) -> None:
        """limit_and_refit_full over the frames given; the frames `sl_out` (indices) published."""
        from motion.body.full import limit_and_refit_full

        needed = np.zeros(len(t), bool)
        for sl in sl_out:
            needed[sl] = True
        # live, a frame the IK gave no pose (motion.body.full.solve_live) leaves with none
        fitted, fit_ok, fit_flags = limit_and_refit_full(t, rot, valid, max_gap_s=self.p["max_gap_s"],
                                                         hinge_clamp_deg=self.p["hinge_clamp_deg"], needed=needed,
                                                         refit_unposed=not self.p["live"], nearest=self.p["nearest"])
        rejected = (np.asarray(fit_flags) == Flag.JOINT_LIMIT) & valid
        flags = flags.copy()
        flags[rejected] = Flag.JOINT_LIMIT
        for sl in sl_out:
            self.publish("checked_body", body_pose_frame(t[sl], root[sl], rot[sl], valid[sl] & ~rejected[sl],
                                                         flags[sl], self.body_text))
            self.publish("body", body_pose_frame(t[sl], root[sl], fitted[sl], fit_ok[sl], fit_flags[sl],
                                                 self.body_text))
        return int(rejected.sum())

    def _emit_body_due(self, newest: float, flush: bool = False) -> None:
        while self.window and self.window[0][0] < newest - self.p["lag_s"] - self.p["history_s"]:
            self.window.popleft()
        t = np.array([w[0] for w in self.window])
        due = [i for i, s in enumerate(t) if s > self.last_out and (flush or s <= newest - self.p["lag_s"])]
        if not due:
            return
        root, rot, valid, flags = (np.stack([w[k] for w in self.window]) for k in range(1, 5))
        self._publish_body(t, root, rot, valid, flags, [slice(i, i + 1) for i in due])
        self.last_out = t[due[-1]]

    def on_end(self) -> None:
        if self.p["live"] and self.window and len(self.window[0]) == 5:
            self._emit_body_due(self.window[-1][0], flush=True)
            return
        if not self.p["live"] and "rotations" in self.buf.parts:
            t, root, rot, valid, flags = (self.buf.get(k) for k in ("stamps", "root", "rotations", "valid", "flags"))
            n = self._publish_body(t, root, rot, valid, flags, list(blocks(len(t), self.p["block"])))
            self.log.info("%d joint-frame(s) outside the full body's limits in %d frames", n, len(t))
            return
        if self.p["live"]:
            if self.window:
                self._emit_due(self.window[-1][0], flush=True)
            return
        if not len(self.buf):
            return
        t, values, valid, flags = (self.buf.get(k) for k in ("stamps", "values", "valid", "flags"))
        ok, rejected, fitted, fit_ok = limit_and_refit(t, values, valid, self.p["preset"], self.p["interval_s"], t,
                                                      self.p["max_gap_s"])
        flags = flags.copy()
        flags[rejected] = Flag.JOINT_LIMIT
        self.log.info("%d angle value(s) outside the %s limits in %d frames", int(rejected.sum()), self.p["preset"], len(t))
        for sl in blocks(len(t), self.p["block"]):
            self.publish("checked", joint_frame(t[sl], values[sl], ok[sl], flags[sl], self.scale, character=self.character))
            self.publish("joints", joint_frame(t[sl], fitted[sl], fit_ok[sl], scale=self.scale, character=self.character))


if __name__ == "__main__":
    raise SystemExit(main(LimitFilter))
