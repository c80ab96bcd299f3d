"""renderer: the final animation and what a user looks at (motion.formats.character_bvh, viz.*).

Takes the final JointFrames (and, when wired, the per-frame flags, the joint values before the
limit filter, the raw and fitted end-effectors, the stereo pairs with their detections — marker
centres (`detections`) or body keypoints (`pose`, triangulate's PoseDetections) — and a ground
truth) and writes to `out_dir`: motion.bvh, joints.csv, effectors.csv, flags.csv, summary.json (as
csv_sink), video.mp4, effectors.png, joints.png and report.html (with the take in 3D: report_take,
viz.take_view). Everything is buffered and written
at end of stream; camera images are kept `image_height` px high and JPEG-compressed (a few tens of
KB a view), so a long take of a high-resolution capture does not fill the memory.

The full body (`body` and `checked_body` wired: limit_filter's BodyPoseFrames; csv_sink): the BVH is
the humanoid skeleton's (motion.formats.humanoid_bvh: Hips, Spine, Chest, Neck, Head, the
clavicles, arms, legs; T-pose rest), the video draws that skeleton (viz.video.write_body_video)
beside the camera images, and the report adds each joint's frames solved, held and rejected and
each whole-body point's (`keypoint_flags`: length_check's keypoints) kept, missing and rejected.

Every camera (graphs/video.yaml's `each:`): one `view_<camera>` input each (CameraFrame, the
capture's `preview_<camera>`) and `views` (triangulate's ViewDetections): the video tiles every
camera's image with its detections (two side by side as a pair, drawn as the pair's detections say;
three or more in two rows) and report.html gives per camera the frames it saw the person in, each
effector's frames seen and set aside, and its reprojection error (not summary.json).

With `pose` (or `detections`) and `flags` wired, the summary and the report count per effector the
frames kept and why the others are missing: not detected in the left or right camera (no person,
low confidence, outside the image, another person), seen in both but not triangulated (off the
epipolar line, reprojection error), no partner frame, or rejected (outlier, length, joint_limit), or held (flags.csv's words).
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from bus.node import Input
from bus.params import Param
from media.scaling import at_most_height
from motion.curves.tracks import effector_accuracy, values_at
from msgs import CameraFrame, EffectorFrame, JointFrame, PoseDetections, StereoDetections, StereoFrame, ViewDetections

from .common import ClipBuffer, nearest_index, wired_inputs
from .csv_sink import CsvSink


def _at(times_src, values, times_dst):
    """Nearest-in-time rows of `values` for each of `times_dst` (camera frames for video frames)."""
    return [values[i] for i in nearest_index(times_src, times_dst)]


def _filled(t, values):
    """(N, ...) values with NaN gaps interpolated (held beyond the ends) per column, all-NaN columns 0:
    a BVH needs a value in every channel."""
    flat = np.array(values, np.float64).reshape(len(t), -1)
    for c in range(flat.shape[1]):
        ok = np.isfinite(flat[:, c])
        if ok.any() and not ok.all():
            flat[:, c] = np.interp(t, t[ok], flat[ok, c])
        elif not ok.any():
            flat[:, c] = 0.0
    return flat.reshape(np.shape(values))


def _view_why(status, side: str) -> list[str]:
    """The reason drawn beside each effector that `side`'s view did not give (PAIR_STATUS codes), else '':
    summary.json's words without the side (motion.capture.pose.PAIR_STATUS: "left: <reason>")."""
    from motion.capture.pose import PAIR_STATUS

    prefix = f"{side}: "
    return [PAIR_STATUS[int(c)][len(prefix):] if PAIR_STATUS[int(c)].startswith(prefix) else "" for c in status]


# The renderer's per-camera image inputs: view_<camera>.
VIEW_PREFIX = "view_"


def _reason_words(reason, aside) -> list[str]:
    """Per effector the word drawn beside it in one view: why the view did not give it
    (motion.capture.pose.MISSING_REASONS), "set aside" (seen, but it disagreed with the other views), else ''."""
    from motion.capture.pose import MISSING_REASONS

    return ["set aside" if a else "" if int(r) == 0 else MISSING_REASONS[int(r)].replace("_", " ")
            for r, a in zip(reason, aside)]


class _LazyPairs:
    """The camera images of each video frame, decoded and drawn when the video writer asks
    (`draw`: the node's drawn_pair, or drawn_views for every camera)."""

    def __init__(self, node, stamps, picks, draw=None):
        self.node, self.stamps, self.picks = node, stamps, picks
        self.draw = draw or node.drawn_pair

    def __iter__(self):
        for k in self.picks:
            yield self.draw(self.stamps[k])


class Renderer(CsvSink):
    """Writes the BVH, CSVs, video, plots and report of a run."""

    type_name = "renderer"
    inputs = {
        **CsvSink.inputs,
        "raw": Input(EffectorFrame, required=False),
        "fitted": Input(EffectorFrame, required=False),
        "frames": Input(StereoFrame, required=False),
        "detections": Input(StereoDetections, required=False),
        "pose": Input(PoseDetections, required=False),
        "views": Input(ViewDetections, required=False),
        "truth": Input(EffectorFrame, required=False),
        "truth_joints": Input(JointFrame, required=False),
    }
    params = {
        "out_dir": Param(str, "out", "output folder"),
        "character": CsvSink.params["character"],
        "soles": CsvSink.params["soles"],
        "video": Param(bool, True, "write video.mp4"),
        "view": Param(str, "three_quarter", "video: the skeleton's view", ("front", "side", "three_quarter")),
        "plots": Param(bool, True, "write effectors.png and joints.png"),
        "codec": Param(str, "mp4v", "video codec: mp4v (cv2) or h264 (browser-playable, imageio-ffmpeg)",
                       ("mp4v", "h264")),
        "image_height": Param(int, 240, "camera images are kept this many px high for the video (at most their own)"),
    }

    @classmethod
    def input_types(cls, spec=None) -> dict:
        """The class's inputs and one `view_<camera>` (CameraFrame: the capture's preview_<camera>) per
        camera the graph wires (graphs/video.yaml's each:), its image a tile of the video."""
        types = super().input_types(spec)
        types.update({name: (CameraFrame, False) for name in wired_inputs(spec) if name.startswith(VIEW_PREFIX)})
        return types

    def out_dir(self) -> str:
        return self.p["out_dir"]

    def setup(self) -> None:
        super().setup()
        if self.p["image_height"] < 16:
            raise ValueError(f"parameter image_height must be >= 16 px, got {self.p['image_height']}")
        self.pairs: dict[float, tuple] = {}   # stamp -> (left JPEG, right JPEG, px scale of the kept images)
        # view_<camera> inputs: stamp -> {camera: (JPEG, px scale, kept height)}, the cameras in the graph's order
        self.tiles: dict[float, dict] = {}
        inputs = self.spec.get("inputs") or {}
        self.tile_cameras = [n[len(VIEW_PREFIX):] for n in inputs if n.startswith(VIEW_PREFIX)]

    def _keep(self, img: np.ndarray) -> tuple[bytes, float]:
        h = self.p["image_height"]
        img = at_most_height(img, h, min_width=2)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 92])
        if not ok:
            raise ValueError(f"cannot JPEG-encode a {img.shape} camera image")
        return buf.tobytes(), img.shape[0]

    def on_message(self, input_name: str, msg) -> None:
        if isinstance(msg, CameraFrame):
            jpeg, h = self._keep(np.asarray(msg.image))
            self.tiles.setdefault(msg.stamp, {})[input_name[len(VIEW_PREFIX):]] = (jpeg, h / np.asarray(msg.image).shape[0], h)
        elif isinstance(msg, ViewDetections):
            b = self.bufs.setdefault(input_name, ClipBuffer())
            b.add(stamps=msg.stamps, px=msg.effectors_px, reason=msg.reason, error=msg.reprojection_error,
                  aside=msg.set_aside, kpx=msg.keypoints_px, frame=msg.frame_index)
            self.view_cameras, self.view_sizes = list(msg.cameras), np.asarray(msg.image_size)
            self.keypoint_names = list(msg.keypoint_names)
        elif isinstance(msg, StereoFrame):
            (left, h), (right, _) = self._keep(np.asarray(msg.left)), self._keep(np.asarray(msg.right))
            # The scale from the message's pixels to the kept image's (a preview may itself be scaled:
            # detections then say the size their pixels refer to).
            self.pairs[msg.stamp] = (left, right, h / np.asarray(msg.left).shape[0], h)
        elif isinstance(msg, PoseDetections):
            b = self.bufs.setdefault(input_name, ClipBuffer())
            b.add(stamps=msg.stamps, left=msg.left_px, right=msg.right_px, fl=msg.found_left, fr=msg.found_right,
                  status=msg.status, lk=msg.left_keypoints_px, rk=msg.right_keypoints_px,
                  height=np.full(len(msg.stamps), msg.image_height, np.int64))
            self.keypoint_names = list(msg.keypoint_names)
        elif isinstance(msg, StereoDetections):
            b = self.bufs.setdefault(input_name, ClipBuffer())
            b.add(stamps=msg.stamps, left=msg.left_px, right=msg.right_px, fl=msg.found_left, fr=msg.found_right)
        else:
            super().on_message(input_name, msg)

    def summary(self) -> dict:
        """csv_sink's summary, plus the accuracy when a ground truth is wired."""
        summary = super().summary()
        final = self.final_motion()
        if final is None and self.final_body() is not None:     # the full body: its effectors by FK
            final = (self.final_body()[0], None, self.full_body_effectors())
        acc = self.accuracy(*final) if final is not None else {}
        if acc:
            summary["accuracy"] = acc
        missing = self.missing_by_effector()
        if missing:
            summary["missing_by_effector"] = missing
        return summary

    def missing_by_effector(self) -> dict:
        """{effector: {"frames", "ok", word: frames}} over the frames of `flags` (or of `raw` when
        `flags` sent nothing), in flags.csv's words (csv_sink.effector_words), a "missing" split by
        its reason from the detections of the nearest pair (pose status, or the marker found flags)."""
        from motion.body.model import EFFECTORS

        words = self.effector_words()
        if words is None or not len(words[0]):
            # A later stage sent nothing (it failed, or had nothing to work on): what triangulate
            # measured still says why each frame is missing.
            raw = self.bufs.get("raw")
            if raw is None or not len(raw):
                return {}
            from .csv_sink import FLAG_WORDS

            words = raw.get("stamps"), FLAG_WORDS[raw.get("flags").reshape(-1, 5)].astype(object)
        t, w = words
        why = np.full(w.shape, "missing", dtype=object)
        pose, det = self.bufs.get("pose"), self.bufs.get("detections")
        if pose is not None and len(pose):
            from motion.capture.pose import PAIR_STATUS

            st = np.array(_at(pose.get("stamps"), pose.get("status").reshape(-1, 5), t))
            why = np.array(PAIR_STATUS, dtype=object)[st]
            why[st == 0] = "missing"
        elif det is not None and len(det):
            fl = np.array(_at(det.get("stamps"), det.get("fl").reshape(-1, 5), t))
            fr = np.array(_at(det.get("stamps"), det.get("fr").reshape(-1, 5), t))
            why = np.where(~fl, "left: not found", np.where(~fr, "right: not found", "not triangulated")).astype(object)
        w = np.where(w == "missing", why, w)
        out = {}
        for i, e in enumerate(EFFECTORS):
            c = {"frames": int(len(t)), "ok": int((w[:, i] == "ok").sum())}
            for r in dict.fromkeys(w[:, i]):
                if r != "ok":
                    c[str(r)] = int((w[:, i] == r).sum())
            out[e] = c
        return out

    def accuracy(self, t, values, effectors) -> dict:
        """Accuracy against a wired ground truth (summary.json's "accuracy"; issue #10's definition):
        effector_rmse_mm over the output's valid samples (motion.curves.tracks.effector_accuracy), and
        the seed's joint angles against the truth's at the output's times (motion.body.ik.joint_angle_accuracy)."""
        acc = {}
        truth = self.bufs.get("truth")
        scale = self.scale if np.isfinite(self.scale) else 1.0
        if truth is not None and len(truth):
            # the scaler scales about the world origin (floor stays at Y = 0)
            acc.update(effector_accuracy(t, effectors, truth.get("stamps"), truth.get("positions"), scale))
        tj = self.bufs.get("truth_joints")
        if tj is not None and len(tj) and values is not None:     # the seed's 15 angles (not the full body)
            from motion.body.ik import joint_angle_accuracy

            true = values_at(tj.get("stamps"), np.unwrap(tj.get("values"), period=360, axis=0), t)
            acc.update(joint_angle_accuracy(values, true))
        return acc

    def report_take(self):
        """The take for report.html's 3D view (viz.take_view.take_data): the skeleton the BVH shows
        (the full body's FK, or the seed's skeleton from the filled angles), contacts.csv's feet and
        per output frame flags.csv's words of the five and the whole-body points' words; None
        without frames."""
        from motion.body.model import EFFECTORS, LIMB_BASES, LIMB_MIDDLES, skeleton_points
        from viz.take_view import take_data

        full, final = self.final_body(), self.final_motion()
        if full is not None:
            from motion.body.full import HUMANOID_JOINTS, HUMANOID_PARENTS

            t, pos, names, parents = full[0], full[4], HUMANOID_JOINTS, HUMANOID_PARENTS
        elif final is not None:
            t = final[0]
            pts = skeleton_points(_filled(t, final[1]), self.character)
            pts["Pelvis"] = 0.5 * (pts["LeftHip"] + pts["RightHip"])       # as the video draws the seed's body
            pts["Neck"] = 0.5 * (pts["LeftShoulder"] + pts["RightShoulder"])
            names = ("Pelvis", "Neck", "Head", *LIMB_BASES, *LIMB_MIDDLES, *EFFECTORS[1:])
            parents = (-1, 0, 1, 1, 1, 0, 0, 3, 4, 5, 6, 7, 8, 9, 10)
            pos = np.stack([pts[n] for n in names], axis=1)
        else:
            return None
        _, c, _ = self.contacts()
        contacts = None if c is None else np.where(c.known, c.planted.astype(float), np.nan)
        words = {}
        ew = self.effector_words()
        if ew is not None and len(ew[0]):
            k = nearest_index(ew[0], t)
            words.update({e: ew[1][k, i] for i, e in enumerate(EFFECTORS)})
        kb, kn = self.bufs.get("keypoint_flags"), getattr(self, "body_point_names", None)
        if kb is not None and len(kb) and kn is not None:
            from .csv_sink import FLAG_WORDS

            f = kb.get("flags").reshape(len(kb), -1)[nearest_index(kb.get("stamps"), t)]
            words.update({p: FLAG_WORDS[f[:, i]] for i, p in enumerate(kn) if p not in words})
        return take_data(t, pos, names, parents, contacts, words)

    def drawn_pair(self, stamp: float) -> tuple:
        """The kept images of the pair at `stamp` with their detections (pose keypoints or markers) drawn."""
        from viz.video import draw_detections, draw_keypoints

        jl, jr, factor, h = self.pairs[stamp]
        left, right = (cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR) for b in (jl, jr))
        if not hasattr(self, "_drawn_from"):   # the buffers' arrays, concatenated once
            self._drawn_from = {name: {k: b.get(k) for k in b.parts} for name in ("pose", "detections")
                                if (b := self.bufs.get(name)) is not None and len(b)}
        pose, det = self._drawn_from.get("pose"), self._drawn_from.get("detections")
        if pose is not None:
            k = int(np.argmin(np.abs(pose["stamps"] - stamp)))
            scale = h / float(pose["height"][k]) if pose["height"][k] > 0 else factor
            st = pose["status"].reshape(-1, 5)[k]
            views = []
            for img, side, px, kp, found in ((left, "left", "left", "lk", "fl"), (right, "right", "right", "rk", "fr")):
                views.append(draw_keypoints(img, pose[kp][k] * scale, self.keypoint_names, pose[px][k] * scale,
                                            pose[found][k], _view_why(st, side)))
            return tuple(views)
        if det is not None:
            k = int(np.argmin(np.abs(det["stamps"] - stamp)))
            left = draw_detections(left, det["left"][k] * factor, det["fl"][k])
            right = draw_detections(right, det["right"][k] * factor, det["fr"][k])
        return left, right

    def drawn_views(self, stamp: float) -> dict:
        """{camera: its kept image at `stamp` with its keypoints and effectors drawn (views: ViewDetections),
        or None where the camera gave no frame}, every camera of the view_ inputs in the graph's order."""
        from viz.video import draw_keypoints

        got = self.tiles.get(stamp, {})
        v = self._drawn_from_views()
        k = int(np.argmin(np.abs(v["stamps"] - stamp))) if v is not None else None
        out = {}
        for cam in self.tile_cameras:
            if cam not in got:
                out[cam] = None
                continue
            jpeg, factor, h = got[cam]
            img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
            if v is not None and cam in self.view_cameras:
                j = self.view_cameras.index(cam)
                size_h = float(self.view_sizes[j][1])
                scale = h / size_h if size_h > 0 else factor
                img = draw_keypoints(img, v["kpx"][k][j] * scale, self.keypoint_names, v["px"][k][j] * scale,
                                     v["reason"][k][j] == 0, _reason_words(v["reason"][k][j], v["aside"][k][j]))
            out[cam] = img
        return out

    def _drawn_from_views(self):
        """The `views` buffer's arrays, concatenated once (None: nothing came)."""
        if not hasattr(self, "_views_arrays"):
            b = self.bufs.get("views")
            self._views_arrays = {k: b.get(k) for k in b.parts} if b is not None and len(b) else None
        return self._views_arrays

    def camera_figures(self) -> list[dict]:
        """Per camera of `views` (report.html): frames it gave a person in, each effector's frames
        seen and set aside, its median and 95th-percentile reprojection error px (None without `views`)."""
        from motion.body.model import EFFECTORS
        from motion.capture.pose import NO_PERSON

        v = self._drawn_from_views()
        if v is None:
            return []
        rows = []
        for j, cam in enumerate(self.view_cameras):
            reason, err = v["reason"][:, j], v["error"][:, j]
            e = err[np.isfinite(err)]
            rows.append({"camera": cam, "frames": int(len(reason)), "person": int((reason != NO_PERSON).any(axis=1).sum()),
                         "seen": {n: int((reason[:, i] == 0).sum()) for i, n in enumerate(EFFECTORS)},
                         "set_aside": {n: int(v["aside"][:, j, i].sum()) for i, n in enumerate(EFFECTORS)},
                         "reprojection_px": [float(np.median(e)), float(np.percentile(e, 95))] if e.size else None})
        return rows

    def _bvh_frames(self, t, arrays, angles=()):
        """The frames on the uniform grid a BVH needs (motion.formats.character_bvh.uniform_frames):
        live stamps with drops resampled to the capture's frame period (else the median step), said
        in the log; joints.csv and the others keep the frames as they came."""
        from motion.formats.character_bvh import uniform_frames

        clock = self.capture_clock()
        nominal = clock.get("frame_period_s") if clock else None
        grid, out, resampled = uniform_frames(t, arrays, nominal, angles)
        if resampled:
            steps = np.diff(t)
            self.log.warning("motion.bvh: the %d frames' stamps are not evenly spaced (steps %.3f-%.3f s: frames "
                             "dropped live); resampled to %d frames at %.2f fps (%s), the gaps interpolated; "
                             "joints.csv and the other files keep the frames as they came", len(t), steps.min(),
                             steps.max(), len(grid), 1.0 / (grid[1] - grid[0]) if len(grid) > 1 else float("nan"),
                             "the capture's rate" if nominal else "the median step")
        return grid, out

    def write_outputs(self) -> list[str]:
        from motion.formats.character_bvh import format_character_bvh
        from viz.plots import plot_effector_curves, plot_joint_curves
        from viz.report import format_summary_text, write_report
        from viz.video import write_skeleton_video

        written = super().write_outputs()
        out = Path(self.out_dir())
        final, full = self.final_motion(), self.final_body()
        if final is None and full is None:
            self.remove_stale(("motion.bvh", "video.mp4", "effectors.png", "joints.png", "report.html"))
            if not written:       # no frame came in: nothing to say in a report either
                return written
            self.log.warning("no joint frames arrived: only the summary and the report are written")
            summary = dict(self.written_summary, title=f"{self.id}: no frames animated")
            write_report(out / "report.html", summary, [])
            for line in format_summary_text(summary).splitlines():
                self.log.info("%s", line)
            return written + [str(out / "report.html")]
        if full is not None:       # the full body: the humanoid BVH (motion.formats.humanoid_bvh)
            from motion.formats.humanoid_bvh import write_humanoid_bvh

            t, root, rot, _, _, body = full
            grid, (root_u, rot_u) = self._bvh_frames(t, [_filled(t, root), _filled(t, rot)], angles=(1,))
            (out / "motion.bvh").write_text(write_humanoid_bvh(grid, root_u, rot_u, body))
        else:
            t, values, _ = final
            filled = _filled(t, values)   # JOINT_COLUMNS: HeadX, HeadY, HeadZ (m), then angles (degrees)
            grid, (pos_u, ang_u) = self._bvh_frames(t, [filled[:, :3], filled[:, 3:]], angles=(1,))
            (out / "motion.bvh").write_text(format_character_bvh(grid, np.hstack([pos_u, ang_u]), self.character))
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
                raw_pos = raw.get("positions")
                if summary.get("heading_deg") is not None:    # the scaler turned the take: turn raw the same way
                    from motion.body.model import rotation_about_y

                    raw_pos = raw_pos @ rotation_about_y(summary["heading_deg"]).T
                floor = summary.get("floor") or {}
                if floor.get("from") == "feet":                # and put it on the floor the scaler found
                    from motion.body.contacts import FloorPlane

                    raw_pos = FloorPlane.from_summary(floor).leveled(raw_pos)
                raw_pos = raw_pos * scale
                plot_effector_curves(out / "effectors.png", raw.get("stamps"), raw_pos,
                                     raw.get("valid"), flt.get("stamps"), flt.get("positions"), flt.get("valid"),
                                     fit.get("stamps"), fit.get("positions"), truth=tr)
                images.append("effectors.png")
            chk = self.bufs.get("checked")
            if chk is not None and len(chk) and full is None:
                from msgs import Flag

                tj = self.bufs.get("truth_joints")
                plot_joint_curves(out / "joints.png", chk.get("stamps"), chk.get("values"),
                                  chk.get("flags") == Flag.JOINT_LIMIT, t, final[1],
                                  truth=(tj.get("stamps"), tj.get("values")) if tj is not None and len(tj) else None)
                images.append("joints.png")
        cameras = self.camera_figures()
        if cameras:
            summary["cameras"] = cameras
        if self.p["video"]:
            cams = None
            if self.tiles and not self.pairs and self.tile_cameras == ["left", "right"] and "pose" in self.bufs:
                # a pair: drawn as it always was (the pair's detections, each effector's pair status)
                self.pairs = {st: (v["left"][0], v["right"][0], v["left"][1], v["left"][2])
                              for st, v in self.tiles.items() if "left" in v and "right" in v}
            elif self.tiles:
                stamps = np.array(sorted(self.tiles))
                cams = _LazyPairs(self, stamps, list(nearest_index(stamps, t)), self.drawn_views)
            if self.pairs:
                stamps = np.array(sorted(self.pairs))
                # Decoded and drawn per video frame, lazily: the kept JPEGs stay the only copy.
                cams = _LazyPairs(self, stamps, list(nearest_index(stamps, t)))
            if full is not None:
                from motion.body.full import HUMANOID_JOINTS, HUMANOID_PARENTS
                from viz.video import write_body_video

                write_body_video(out / "video.mp4", t, full[4], HUMANOID_JOINTS, HUMANOID_PARENTS, camera_frames=cams,
                                 view=self.p["view"], codec=self.p["codec"])
            else:
                write_skeleton_video(out / "video.mp4", t, final[1], self.character, camera_frames=cams,
                                     view=self.p["view"], codec=self.p["codec"])
            written.append(str(out / "video.mp4"))
        write_report(out / "report.html", summary, images, take=self.report_take())
        written += [str(out / i) for i in images] + [str(out / "report.html")]
        for line in format_summary_text(summary).splitlines():
            self.log.info("%s", line)
        return written


if __name__ == "__main__":
    from bus.node import main

    raise SystemExit(main(Renderer))
