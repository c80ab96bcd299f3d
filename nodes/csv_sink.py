"""csv_sink: writes what the positions path produced (the motion pipeline's file outputs).

In `dir`: joints.csv (final joint angles, JOINT_COLUMNS), effectors.csv (the character's
end-effectors by FK of those angles, same times, POSITION_COLUMNS), flags.csv (one row per input
frame: time, then ok / missing / outlier / length / clamped / joint_limit / held per effector), actor.yaml (the actor's
body, when the scaler estimated or was given one), contacts.csv (one row per output frame, effectors.csv's
times: time, LeftFoot, RightFoot, 1 where that foot is planted, 0 where it is not, empty where the foot
is not known; found from effectors.csv's ankles and, where `keypoint_flags` carries them, the heels and
toes of that frame by motion.body.contacts.foot_contacts), markers.trc
(the take's points as a TRC marker file for OpenSim and Pose2Sim: `keypoint_flags`' points, else
`flags`' five, in the conventions' names, millimetres, Y up, empty where a point is missing or
rejected; motion.formats.trc.format_trc) and summary.json:
  frames_in    rows of flags.csv (input frames), null when `flags` is not connected
  frames_out   rows of joints.csv
  scale        the actor-to-character scale the frames carried
  missing      effector samples missing on input (empty, nan or inf cells, frames not seen)
  rejected     outlier: effector samples flagged by outlier_filter; length: hands/feet flagged by
               length_check (limb-frames); joint_limit: limb-frames with an angle outside the
               limits (from `checked`)
  clamped      hands/feet length_check pulled onto the reach sphere (beyond reach by less than the
               noise; valid, not counted as rejected)
  character    the character's YAML fields (the one effectors.csv is computed with; `character:
               auto`: the body in the messages, i.e. the estimated actor or the scaler's character)
  actor        the actor's body as the scaler estimated it (or was given), null when not known;
               also written as actor.yaml, a character file the user can reuse (`--set
               scaler.actor=actor.yaml` skips the live warm-up, `…character=actor.yaml` reuses it)
  noise_m      the hands' and feet's measured jitter (m, in the character's size), null if unknown
  heading_deg  the turn about +Y the scaler gave the take to face +Z (heading auto), else null
  floor        where the take's floor came from: {"from": "calibration"} (kept), or {"from": "feet",
               "offset_m", "tilt_deg", "tilt_toward_deg", "sole_points", "soles", "ankle_height_m",
               "tilt_fit", "tilt_sigma_deg", "footprints", "up"}: the plane under the planted feet (their
               heels and toes where the take has them: sole_points true, soles the model of where
               they stand (mediapipe, vertices); else the ankles lowered by ankle_height_m) the
               scaler moved to Y = 0 (its height at the origin and its tilt, before); tilt_fit
               "plane" (the footprints give the tilt), "line" (along one direction only), "prior"
               (none: the feet stand too close together, the calibration's up is kept within
               tilt_sigma_deg); up "calibration", or "cameras" (scaler floor_up: the level of a
               calibration file's cameras' image rows held instead); null when no scaler said
  retarget     how the actor was put on the character: auto (the actor is the character), limbs,
               pose or head_height (motion.body.retarget)
  actor_fields per field of the estimated actor: measured, or assumed (a prior scaled by what was
               measured: the take had too few frames of that limb); null when not estimated
  contacts     per foot: frames planted, planted stretches, frames known (contacts.csv), or
               {"error": why} when the take has no slow ankle to find them from
  faults       what the run's nodes reported as faults of the take (a camera that stopped, frames
               a camera gave no person for, a node respawned, a limb never seen), each naming the
               file, camera and frames; empty for a complete take (bus.node.Node.fault)
  live         a live run (a capture's clock, Node.share_clock): the full body's poses as they
               arrived here (nodes.common.LiveMeter): rate_hz, latency_ms_p50, latency_ms_p95
               (glass-to-pose) of the steady stream, dropped (camera frames that became no pose),
               poses, steady_poses, first_pose_s (the first frame to the first pose); null offline
The full body (`body` wired: the limit filter's BodyPoseFrames, `joints` then optional): joints.csv
holds the humanoid skeleton's channels as the BVH has them (time, Hips X/Y/Z position, then each
joint's Z, X, Y rotation, motion.body.full.HUMANOID_JOINTS), effectors.csv the five end-effectors
by its forward kinematics (motion.body.full.full_body_fk: Head, the wrists, the ankles; empty
where a joint of the chain above them is neither solved nor filled: the BVH holds a pose there),
actor.yaml gains the `full_body:` bone lengths, and the summary's "full_body" (the lengths and which
were measured), "missing_by_joint" (per joint: its frames by what the BVH does there, JOINT_WORDS:
solved, solved stretched straight, filled by the spline, held, at rest) and "missing_by_keypoint"
(per whole-body point, from `keypoint_flags`: ok, missing, outlier, length, flags.csv's words).
flags.csv's word is the animation's too: where the input kept a point and effectors.csv has none
at that frame, "joint_limit" or "held" (effector_words), and the summary counts those words.
It buffers everything and writes at end of stream, so the order in which its inputs arrive does
not matter. A value is written as an empty cell where it is missing. A take that animated no
frame writes only summary.json (what came in, and why nothing came out), or nothing at all when
no frame came in; an earlier run's files of those names in `dir` are removed, and the run does
not say "outputs written".
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from bus.node import Input, Node, main
from bus.params import Param
from motion.body.full import JOINT_WORDS  # noqa: F401 (what the BVH does with a joint: re-exported, tests)
from msgs import EffectorFrame, Flag, JointFrame
from msgs.types import BodyPoseFrame, KeypointFrame

from .common import (FULL_BODY_KEY, SOLES_PARAM, CharacterSource, ClipBuffer, LiveMeter, character_param, full_body_of,
                     nearest_index, wired_inputs)

def body_pose_columns() -> tuple:
    """joints.csv's columns for the full body: the BVH's channels (Hips position, then Z X Y rotations)."""
    from motion.body.full import HUMANOID_JOINTS

    return ("Hips_Xposition", "Hips_Yposition", "Hips_Zposition") + tuple(
        f"{j}_{a}rotation" for j in HUMANOID_JOINTS for a in "ZXY")


# What a sink writes with frames (renderer: more), removed when this run animated no frame.
STALE_OUTPUTS = ("joints.csv", "effectors.csv", "flags.csv", "contacts.csv", "markers.trc", "actor.yaml")
FLAG_WORDS = np.array([Flag.NAMES.get(i, "ok") for i in range(256)], dtype=object)


class CsvSink(Node):
    """Writes joints.csv, effectors.csv, flags.csv and summary.json."""

    type_name = "csv_sink"
    inputs = {
        "joints": JointFrame,
        "flags": Input(EffectorFrame, required=False),
        "checked": Input(JointFrame, required=False),
        "body": Input(BodyPoseFrame, required=False),
        "checked_body": Input(BodyPoseFrame, required=False),
        "keypoint_flags": Input(KeypointFrame, required=False),
    }
    outputs = {}
    params = {
        "dir": Param(str, "out", "output folder"),
        "character": character_param("character YAML (for effectors.csv by FK), or auto: the body in the messages"),
        "soles": SOLES_PARAM,
    }

    @classmethod
    def input_types(cls, spec=None) -> dict:
        types = super().input_types(spec)
        if "body" in wired_inputs(spec):        # the full body's pose: the seed's joints are not needed
            types["joints"] = (JointFrame, False)
        return types

    @property
    def character(self):
        """The character effectors.csv (and the renderer's BVH and video) is computed with."""
        return self.characters.get(self.log)

    def setup(self) -> None:
        self.characters = CharacterSource(self.p["character"])
        self.bufs: dict[str, ClipBuffer] = {}
        self.scale = float("nan")
        self.last_wall = None
        self.live = LiveMeter(self)   # a live run's latency, rate and lost frames (summary.json's live)

    def on_message(self, input_name: str, msg) -> None:
        self.last_wall = time.time()
        self.characters.update(msg)
        b = self.bufs.setdefault(input_name, ClipBuffer())
        if isinstance(msg, BodyPoseFrame):
            if input_name == "body":
                self.live.observe(msg.stamps)
            b.add(stamps=msg.stamps, root=msg.root_position, rotations=msg.rotations, valid=msg.valid, flags=msg.flags)
            if msg.body and msg.body != getattr(self, "body_text", ""):
                import json

                self.body_text = msg.body
                self.full_body = full_body_of(json.loads(msg.body), f"input {input_name} body")
            return
        if isinstance(msg, KeypointFrame):
            self.body_point_names = list(msg.names)
        if isinstance(msg, JointFrame):
            b.add(stamps=msg.stamps, values=msg.values, valid=msg.valid, flags=msg.flags)
            if input_name == "joints" and np.isfinite(msg.scale):
                self.scale = msg.scale
        else:
            b.add(stamps=msg.stamps, positions=msg.positions, valid=msg.valid, flags=msg.flags)
            if np.isfinite(msg.scale):
                self.scale = msg.scale

    def out_dir(self) -> str:
        return self.p["dir"]

    def flags_buffer(self) -> ClipBuffer | None:
        """The per-input-frame flags (empty when wired but silent, None when not wired)."""
        return self.bufs.get("flags", ClipBuffer() if "flags" in self.spec.get("inputs", {}) else None)

    def final_motion(self):
        """(times, joint values with NaN where invalid, the character's end-effectors by FK), or
        None when no joint frame arrived; computed once, for every file that needs it."""
        if not hasattr(self, "_final"):
            from motion.body.model import forward_kinematics

            joints = self.bufs.get("joints")
            self._final = None
            if joints is not None and len(joints):
                t, values = joints.get("stamps"), np.where(joints.get("valid"), joints.get("values"), np.nan)
                self._final = t, values, forward_kinematics(values, self.character)
        return self._final

    def final_body(self):
        """The full body's final pose: (times, root (N, 3), rotations (N, J, 3) degrees, valid (N, J),
        joint positions by FK (N, J, 3), the FullBody), or None when no BodyPoseFrame with a body arrived."""
        if not hasattr(self, "_final_body"):
            from motion.body.full import full_body_fk

            b = self.bufs.get("body")
            self._final_body = None
            if b is not None and len(b) and getattr(self, "full_body", None) is not None:
                t, root, rot, valid = b.get("stamps"), b.get("root"), b.get("rotations"), b.get("valid")
                self._final_body = t, root, rot, valid, full_body_fk(root, rot, self.full_body), self.full_body
        return self._final_body

    def full_body_effectors(self) -> np.ndarray | None:
        """(N, 5, 3) the five end-effectors by the full body's FK, NaN where a joint of the chain to
        one is not solved (or the root is unknown); None without a full body."""
        final = self.final_body()
        if final is None:
            return None
        from motion.body.full import effectors_where_solved

        _, root, _, valid, pos, _ = final
        return effectors_where_solved(root, valid, pos)

    def output_effectors(self):
        """(times, (N, 5, 3)) the end-effectors effectors.csv holds, or None when no frame was animated."""
        final, full = self.final_motion(), self.final_body()
        if full is not None:
            return full[0], self.full_body_effectors()
        return (final[0], final[2]) if final is not None else None

    def effector_words(self):
        """(stamps, (N, 5) words) of flags.csv: per input frame the flags' word (ok, missing, outlier,
        length, clamped), except where the input kept a point (ok, clamped) and the animation did not:
        "joint_limit" where the limits rejected a joint of its limb (its neck for the head; effectors.csv has the spline's
        value there, or none), "held" where effectors.csv has none for another reason (a joint of its
        chain not solved: another point driving it missing; the BVH holds a pose there). One word per
        frame and point for every file and the summary; None when `flags` is not wired."""
        flags = self.flags_buffer()
        if flags is None:
            return None
        if not len(flags):
            return np.zeros(0), np.zeros((0, 5), object)
        t, f = flags.get("stamps"), flags.get("flags").reshape(-1, 5)
        words = FLAG_WORDS[f].astype(object)
        eff = self.output_effectors()
        if eff is None or not len(eff[0]):
            return t, words
        te, pos = eff
        k = nearest_index(te, t)
        same = np.abs(te[k] - t) < 1e-6                      # an output frame at this input frame
        lost = same[:, None] & ~np.isfinite(pos[k]).all(axis=2) & np.isin(f, (Flag.OK, Flag.CLAMPED))
        limit = np.zeros_like(lost)
        full, cb, chk = self.final_body(), self.bufs.get("checked_body"), self.bufs.get("checked")
        if full is not None and cb is not None and len(cb):
            from motion.body.full import effectors_limit_rejected

            jl = cb.get("flags").reshape(len(cb), -1) == Flag.JOINT_LIMIT
            limit = effectors_limit_rejected(jl[nearest_index(cb.get("stamps"), te[k])])
        elif full is None and chk is not None and len(chk):   # the seed's body: a hand's or foot's limb
            jl = (chk.get("flags").reshape(-1, 15)[:, 3:].reshape(-1, 4, 3) == Flag.JOINT_LIMIT).any(axis=2)
            kc = nearest_index(chk.get("stamps"), te[k])
            limit[:, 1:] = jl[kc]
        kept = np.isin(f, (Flag.OK, Flag.CLAMPED))
        words[kept & same[:, None] & limit] = Flag.NAMES[Flag.JOINT_LIMIT]   # a value there is the spline's
        words[lost & ~limit] = "held"
        return t, words

    def contacts(self):
        """(times, Contacts or None, summary entry) of effectors.csv's feet (motion.body.contacts), computed
        once; None when no frame was animated."""
        if not hasattr(self, "_contacts"):
            from motion.body.contacts import SOLE_MODELS, ContactError, foot_contacts

            self._contacts = None
            eff = self.output_effectors()
            if eff is not None:
                t, pos = eff
                try:
                    # a foot effectors.csv does not have is not known, whatever its sole points
                    seen = np.isfinite(pos[:, 3:5]).all(axis=-1)[..., None]
                    soles = [None if p is None else np.where(seen, p, np.nan) for p in self.sole_points(t)]
                    c = foot_contacts(t, pos[:, 3:5], *soles, soles=SOLE_MODELS[self.p["soles"]])
                    entry = c.summary()
                except ContactError as e:
                    c, entry = None, {"error": str(e)}
                    self.log.warning("contacts: %s; contacts.csv has no contact", e)
                self._contacts = t, c, entry
        return self._contacts

    def sole_points(self, times) -> tuple:
        """(heels, toes) (N, 2, 3) of `keypoint_flags` at the output frames `times` (NaN where that
        frame has none), each None where the take carries none (motion.body.contacts.foot_points)."""
        from motion.body.contacts import foot_points

        b, names = self.bufs.get("keypoint_flags"), getattr(self, "body_point_names", None)
        if b is None or not len(b) or names is None or not len(times):
            return None, None
        tk = b.get("stamps")
        _, heels, toes = foot_points(names, b.get("positions").reshape(len(tk), len(names), 3),
                                     b.get("valid").reshape(len(tk), len(names)))
        k = nearest_index(tk, times)
        same = np.abs(tk[k] - times) < 1e-6
        return tuple(None if p is None else np.where(same[:, None, None], p[k], np.nan) for p in (heels, toes))

    def contacts_text(self) -> str:
        """contacts.csv: time, LeftFoot, RightFoot (1 planted, 0 not, empty unknown)."""
        from motion.formats.tables import format_contacts_csv

        t, c, _ = self.contacts()
        return format_contacts_csv(t, None if c is None else c.planted, None if c is None else c.known)

    def markers_text(self) -> str | None:
        """markers.trc: the take's points (`keypoint_flags`, else `flags`) in the conventions' names,
        millimetres, Y up, empty cells where a point is not valid; None when neither input sent a frame."""
        from motion.body.model import EFFECTORS
        from motion.formats.trc import format_trc

        b = self.bufs.get("keypoint_flags")
        names = getattr(self, "body_point_names", None)
        if b is None or not len(b) or names is None:
            b, names = self.bufs.get("flags"), list(EFFECTORS)
        if b is None or not len(b):
            return None
        t, pos, valid = b.get("stamps"), b.get("positions"), b.get("valid")
        pos = np.where(valid[..., None], pos.reshape(len(t), len(names), 3), np.nan)
        return format_trc(t, names, pos, units="mm", up="Y", file_name="markers.trc")

    def flag_counts(self, name: str, labels, width: int) -> dict:
        """{label: {"frames", "ok", flag name: frames}} of the flags buffered on input `name` (N, width)."""
        b = self.bufs.get(name)
        if b is None or not len(b):
            return {}
        f = b.get("flags").reshape(-1, width)
        out = {}
        for i, label in enumerate(labels):
            c = {"frames": int(len(f)), "ok": int((f[:, i] == Flag.OK).sum())}
            for code, word in Flag.NAMES.items():
                if code != Flag.OK and (f[:, i] == code).any():
                    c[word] = int((f[:, i] == code).sum())     # flags.csv's words
            out[label] = c
        return out

    def joint_behaviour(self) -> dict:
        """summary.json's missing_by_joint: per joint of the full body, its frames by what the BVH does
        there (motion.body.full.joint_behaviour, JOINT_WORDS), from `checked_body` when it has every frame."""
        from motion.body.full import joint_behaviour

        t, _, _, valid, _, _ = self.final_body()
        cb = self.bufs.get("checked_body")
        if cb is not None and len(cb) == len(t):
            return joint_behaviour(valid, cb.get("valid").reshape(len(t), -1), cb.get("flags").reshape(len(t), -1))
        return joint_behaviour(valid, valid)        # no checked_body: the final pose is all it says

    def summary(self) -> dict:
        flags = self.flags_buffer()
        eflags = flags.get("flags").reshape(-1, 5) if flags is not None else np.zeros((0, 5), np.uint8)
        checked = self.bufs.get("checked")
        jflags = checked.get("flags").reshape(-1, 15) if checked is not None else np.zeros((0, 15), np.uint8)
        joints = self.bufs.get("joints")
        limb_rejected = (jflags[:, 3:].reshape(len(jflags), 4, 3) == Flag.JOINT_LIMIT).any(axis=2)
        full = self.final_body()
        if full is not None:       # the full body: joint-frames outside its limits, the joints' frames out
            from motion.body.full import HUMANOID_JOINTS

            cb = self.bufs.get("checked_body")
            limb_rejected = (cb.get("flags") == Flag.JOINT_LIMIT) if cb is not None and len(cb) else np.zeros(0)
            joints = self.bufs.get("body")
        body = self.characters.body
        character = self.characters.character
        noise = body["noise_m"] if body is not None else float("nan")
        out = {
            "frames_in": int(len(eflags)) if flags is not None else None,
            "frames_out": int(len(joints)) if joints is not None else 0,
            "scale": None if not np.isfinite(self.scale) else float(self.scale),
            "missing": int((eflags == Flag.MISSING).sum()),
            "rejected": {"outlier": int((eflags == Flag.OUTLIER).sum()), "length": int((eflags == Flag.LENGTH).sum()),
                         "joint_limit": int(limb_rejected.sum())},
            "clamped": int((eflags == Flag.CLAMPED).sum()),
            "character": None if character is None else character.to_dict(),
            "actor": None if body is None or body["actor"] is None else body["actor"].to_dict(),
            "noise_m": float(noise) if np.isfinite(noise) else None,
            "retarget": None if body is None else body["retarget"],
            "heading_deg": None if body is None or not np.isfinite(body["heading_deg"]) else body["heading_deg"],
            "floor": None if body is None else body.get("floor"),
            "joint_centres": None if body is None else body.get("joint_centres"),
            "actor_fields": None if body is None or not body["actor_fields"] else body["actor_fields"],
            "faults": [f["text"] if f.get("node") == "supervisor" else f"{f['node']}: {f['text']}"
                       for f in self.run_faults()],
            "live": self.live.summary(),
        }
        contacts = self.contacts()
        if contacts is not None:
            out["contacts"] = contacts[2]
        if full is not None:
            out["body"] = "full"
            out["full_body"] = full[5].to_dict()
            out["missing_by_joint"] = self.joint_behaviour()
            names = getattr(self, "body_point_names", None)
            if names is not None:
                out["missing_by_keypoint"] = {k: v for k, v in self.flag_counts("keypoint_flags", names,
                                                                                len(names)).items() if k in names[5:]}
        return out

    def write_outputs(self) -> list[str]:
        from motion.body.model import EFFECTORS
        from motion.formats.tables import format_joints_csv, format_positions_csv

        out = Path(self.out_dir())
        final, full = self.final_motion(), self.final_body()
        if final is None and full is None:
            # No frame was animated: no CSV pretends otherwise, and an earlier run's must not pass
            # for this run's. What came in (frames triangulate saw) is still said in summary.json.
            self.remove_stale(STALE_OUTPUTS)
            if not self.frames_seen():
                return []
            out.mkdir(parents=True, exist_ok=True)
            self.written_summary = self.summary()
            (out / "summary.json").write_text(json.dumps(self.written_summary, indent=2) + "\n")
            return [str(out / "summary.json")]
        out.mkdir(parents=True, exist_ok=True)
        written = ["joints.csv", "effectors.csv"]
        t, values, effectors = final if final is not None else (None, None, None)
        if full is not None:
            from motion.formats.tables import format_table

            t, root, rot, _, _, _ = full
            (out / "joints.csv").write_text(format_table(t, np.hstack([root, rot.reshape(len(t), -1)]),
                                                         body_pose_columns()))
            (out / "effectors.csv").write_text(format_positions_csv(t, self.full_body_effectors()))
        else:
            (out / "joints.csv").write_text(format_joints_csv(t, values))
            (out / "effectors.csv").write_text(format_positions_csv(t, effectors))
        words = self.effector_words()
        if words is not None:
            lines = ["time," + ",".join(EFFECTORS)]
            lines += [repr(float(t)) + "," + ",".join(row) for t, row in zip(*words)]
            (out / "flags.csv").write_text("\n".join(lines) + "\n")
            written.append("flags.csv")
        (out / "contacts.csv").write_text(self.contacts_text())
        written.append("contacts.csv")
        markers = self.markers_text()
        if markers is not None:
            (out / "markers.trc").write_text(markers)
            written.append("markers.trc")
        elif (out / "markers.trc").exists():   # an earlier run's must not pass for this run's
            (out / "markers.trc").unlink()
        self.written_summary = self.summary()
        body = self.characters.body
        if body is not None and body["actor"] is not None:      # what the summary's "actor" says
            from motion.body.actor import character_yaml

            text = character_yaml(
                body["actor"],
                "The actor's body, as the scaler estimated it from the capture (motion.body.actor) or was given it.\n"
                "A character file: --set scaler.actor=actor.yaml (no warm-up) or --set scaler.character=actor.yaml.")
            if body.get("full_body") is not None:      # the full body's bone lengths (motion.body.full.FullBody)
                import yaml

                fb = dict(body["full_body"])
                fb = {**{k: round(float(v), 5) for k, v in fb.items() if k != "measured"},
                      "measured": list(fb.get("measured", []))}
                text += "# The full body's bone lengths (m); measured: those seen in the take, the others assumed.\n"
                text += yaml.safe_dump({FULL_BODY_KEY: fb}, sort_keys=False)
            (out / "actor.yaml").write_text(text)
            written.append("actor.yaml")
        elif (out / "actor.yaml").exists():   # an earlier run's must not pass for this run's
            (out / "actor.yaml").unlink()
        (out / "summary.json").write_text(json.dumps(self.written_summary, indent=2) + "\n")
        written.append("summary.json")
        return [str(out / w) for w in written]

    def frames_seen(self) -> int:
        """Frames any input brought (0: the take produced no frame, and nothing is written)."""
        return max((len(b) for b in self.bufs.values()), default=0)

    def remove_stale(self, names) -> None:
        """An earlier run's outputs in the folder (`names`) must not pass for this run's."""
        gone = [n for n in names if (Path(self.out_dir()) / n).is_file()]
        for n in gone:
            (Path(self.out_dir()) / n).unlink()
        if gone:
            self.log.info("removed an earlier run's %s from %s", ", ".join(gone), self.out_dir())

    def on_end(self) -> None:
        if self.last_wall is not None:  # for benchmarks (bench/throughput.py reads it)
            self.log.info("last message at wall time %.6f", self.last_wall)
        paths = self.write_outputs()
        if self.final_motion() is not None or self.final_body() is not None:   # "outputs written": frames were
            self.report("outputs", paths=[self.out_dir()])
        if paths:
            self.log.info("wrote %s", ", ".join(Path(p).name for p in paths))
        else:
            self.log.warning("no frame came in: nothing written to %s", self.out_dir())


if __name__ == "__main__":
    raise SystemExit(main(CsvSink))
