"""renderer: the final animation and what a user looks at (motion.character_bvh, viz.*).

Takes the final JointFrames (and, when wired, the per-frame flags, the joint values before the
limit filter, the raw and fitted end-effectors, the stereo pairs with their detections and a
ground truth) and writes to `out_dir`: motion.bvh, joints.csv, effectors.csv, flags.csv,
summary.json (as csv_sink), video.mp4, effectors.png, joints.png and report.html. Everything is
buffered and written at end of stream; stereo pairs are kept at half size to bound memory.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from bus.node import Input
from bus.params import Param
from msgs import EffectorFrame, JointFrame, StereoDetections, StereoFrame

from .common import ClipBuffer
from .csv_sink import CsvSink


def _at(times_src, values, times_dst):
    """Nearest-in-time rows of `values` for each of `times_dst` (camera frames for video frames)."""
    idx = np.clip(np.searchsorted(times_src, times_dst), 0, len(times_src) - 1)
    prev = np.clip(idx - 1, 0, len(times_src) - 1)
    pick = np.where(np.abs(times_src[prev] - times_dst) < np.abs(times_src[idx] - times_dst), prev, idx)
    return [values[i] for i in pick]


def _interp(t_src, v_src, t_dst):
    """Linear interpolation of (N, ...) values at t_dst; NaN outside t_src."""
    flat = v_src.reshape(len(t_src), -1)
    out = np.stack([np.interp(t_dst, t_src, flat[:, c], left=np.nan, right=np.nan) for c in range(flat.shape[1])], 1)
    return out.reshape((len(t_dst),) + v_src.shape[1:])


class Renderer(CsvSink):
    """Writes the BVH, CSVs, video, plots and report of a run."""

    type_name = "renderer"
    inputs = {
        **CsvSink.inputs,
        "raw": Input(EffectorFrame, required=False),
        "fitted": Input(EffectorFrame, required=False),
        "frames": Input(StereoFrame, required=False),
        "detections": Input(StereoDetections, required=False),
        "truth": Input(EffectorFrame, required=False),
        "truth_joints": Input(JointFrame, required=False),
    }
    params = {
        "out_dir": Param(str, "out", "output folder"),
        "character": CsvSink.params["character"],
        "video": Param(bool, True, "write video.mp4"),
        "view": Param(str, "three_quarter", "video: the skeleton's view", ("front", "side", "three_quarter")),
        "plots": Param(bool, True, "write effectors.png and joints.png"),
        "codec": Param(str, "mp4v", "video codec: mp4v (cv2) or h264 (browser-playable, imageio-ffmpeg)",
                       ("mp4v", "h264")),
    }

    def out_dir(self) -> str:
        return self.p["out_dir"]

    def setup(self) -> None:
        super().setup()
        self.pairs: dict[float, tuple] = {}

    def on_message(self, input_name: str, msg) -> None:
        if isinstance(msg, StereoFrame):
            half = [cv2.resize(np.asarray(im), None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
                    for im in (msg.left, msg.right)]
            self.pairs[msg.stamp] = tuple(half)
        elif isinstance(msg, StereoDetections):
            b = self.bufs.setdefault(input_name, ClipBuffer())
            b.add(stamps=msg.stamps, left=msg.left_px, right=msg.right_px, fl=msg.found_left, fr=msg.found_right)
        else:
            super().on_message(input_name, msg)

    def summary(self) -> dict:
        """csv_sink's summary, plus the accuracy when a ground truth is wired."""
        summary = super().summary()
        final = self.final_motion()
        acc = self.accuracy(*final) if final is not None else {}
        if acc:
            summary["accuracy"] = acc
        return summary

    def accuracy(self, t, values, effectors) -> dict:
        acc = {}
        truth = self.bufs.get("truth")
        scale = self.scale if np.isfinite(self.scale) else 1.0
        if truth is not None and len(truth):
            true = _interp(truth.get("stamps"), truth.get("positions"), t)
            true = true * scale  # the scaler scales about the world origin (floor stays at Y = 0)
            err = np.linalg.norm(effectors - true, axis=-1)
            ok = np.isfinite(err)
            if ok.any():
                acc["effector_rmse_mm"] = float(1000 * np.sqrt(np.mean(err[ok] ** 2)))
        tj = self.bufs.get("truth_joints")
        if tj is not None and len(tj):
            from motion.body import JOINT_COLUMNS
            from motion.ik import pose_angle_difference

            true = _interp(tj.get("stamps"), np.unwrap(tj.get("values"), period=360, axis=0), t)
            d = pose_angle_difference(values, true)   # the two representations of a pose are one
            per = {}
            for c, name in enumerate(JOINT_COLUMNS[3:]):
                ok = np.isfinite(d[:, c])
                if ok.any():
                    per[name] = float(np.sqrt(np.mean(d[ok, c] ** 2)))
            if per:
                acc["joint_rmse_deg"] = float(np.sqrt(np.mean(np.square(list(per.values())))))
        return acc

    def write_outputs(self) -> list[str]:
        from motion.character_bvh import format_character_bvh
        from viz.plots import plot_effector_curves, plot_joint_curves
        from viz.report import format_summary_text, write_report
        from viz.video import draw_detections, write_skeleton_video

        written = super().write_outputs()
        out = Path(self.out_dir())
        final = self.final_motion()
        if final is None:
            self.log.warning("no joint frames arrived: only the summary is written")
            return written
        t, values, _ = final
        # The BVH needs a value in every channel: hold the last valid value across gaps.
        filled = values.copy()
        for c in range(filled.shape[1]):
            ok = np.isfinite(filled[:, c])
            if ok.any() and not ok.all():
                filled[:, c] = np.interp(t, t[ok], filled[ok, c])
            elif not ok.any():
                filled[:, c] = 0.0
        (out / "motion.bvh").write_text(format_character_bvh(t, filled, self.character))
        written.append(str(out / "motion.bvh"))
        summary = dict(self.written_summary)   # as summary.json has it, plus the report's headings
        summary["title"] = f"{self.id}: {len(t)} frames"
        summary["stages"] = {"outliers": summary["rejected"]["outlier"], "limb lengths": summary["rejected"]["length"],
                             "joint limits": summary["rejected"]["joint_limit"]}
        images = []
        if self.p["plots"]:
            raw, flt, fit = self.bufs.get("raw"), self.bufs.get("flags"), self.bufs.get("fitted")
            if raw is not None and flt is not None and fit is not None and len(raw) and len(flt) and len(fit):
                scale = self.scale if np.isfinite(self.scale) else 1.0
                truth = self.bufs.get("truth")
                tr = (truth.get("stamps"), truth.get("positions") * scale) if truth is not None and len(truth) else None
                plot_effector_curves(out / "effectors.png", raw.get("stamps"), raw.get("positions") * scale,
                                     raw.get("valid"), flt.get("stamps"), flt.get("positions"), flt.get("valid"),
                                     fit.get("stamps"), fit.get("positions"), truth=tr)
                images.append("effectors.png")
            chk = self.bufs.get("checked")
            if chk is not None and len(chk):
                from msgs import Flag

                tj = self.bufs.get("truth_joints")
                plot_joint_curves(out / "joints.png", chk.get("stamps"), chk.get("values"),
                                  chk.get("flags") == Flag.JOINT_LIMIT, t, values,
                                  truth=(tj.get("stamps"), tj.get("values")) if tj is not None and len(tj) else None)
                images.append("joints.png")
        if self.p["video"]:
            cams = None
            if self.pairs:
                stamps = np.array(sorted(self.pairs))
                det = self.bufs.get("detections")
                drawn = []
                for s in stamps:
                    left, right = self.pairs[s]
                    if det is not None and len(det):
                        k = int(np.argmin(np.abs(det.get("stamps") - s)))
                        left = draw_detections(left, det.get("left")[k] * 0.5, det.get("fl")[k])
                        right = draw_detections(right, det.get("right")[k] * 0.5, det.get("fr")[k])
                    drawn.append((left, right))
                cams = _at(stamps, drawn, t)
            write_skeleton_video(out / "video.mp4", t, values, self.character, camera_frames=cams,
                                 view=self.p["view"], codec=self.p["codec"])
            written.append(str(out / "video.mp4"))
        write_report(out / "report.html", summary, images)
        written += [str(out / i) for i in images] + [str(out / "report.html")]
        for line in format_summary_text(summary).splitlines():
            self.log.info("%s", line)
        return written


if __name__ == "__main__":
    from bus.node import main

    raise SystemExit(main(Renderer))
