"""ik_solver: end-effectors -> the seed's 15 joint values (motion.body.ik), or whole-body keypoints ->
the full body's pose (motion.body.full).

`body: seed` (and always with an `effectors` input): the seed's closed-form IK per limb. θ1 is
kept continuous along the stream (motion.body.ik picks each frame's branch nearest the previous
frame's θ1). Offline (default) the node solves the whole clip in one call at end of stream, so its
output is bit-identical whatever the block size of its input. Live it solves each message as it
comes and carries the last θ1 per limb to the next one (the same angles to rounding, ~1e-13°). An
unreachable target gives the straight limb towards it, flagged UNREACHABLE (still valid).
`character: auto` (the default) solves for the body in the messages (the scaler's estimate of the
actor, or its named character) and passes that body on in each JointFrame's `character` field.
With a `keypoints` input, `body: seed` solves the five first points the same way.

`body: full` (the default with a `keypoints` input): motion.body.full.solve_full_body, analytic per
segment with the bone lengths held, publishing BodyPoseFrame on `body`. The bone lengths are the
full body the scaler measured (in the messages' body text); with none there (no scaler upstream)
they are estimated here, over the take offline or over the first `warmup_s` live
(motion.body.full.estimate_full_body). A point missing in a frame holds the joint it drives
(flagged): offline from the nearest solved frame (the pelvis of a frame whose hips are not seen, between two
that see them: interpolated between those two), live from the last message's pose
(motion.body.full.solve_full_body's `previous`) while it is fresh: a frame whose hips are not seen
holds the pelvis `max_hold_s` from the last frame that saw them, then has no pose (every joint
invalid: its root would be where the person was; motion.body.full.solve_live).

`plant: true` (off by default; `body: full`, offline): each foot's contacts are found from the take's
ankles (heels and toes where the keypoints carry them) as contacts.csv's are
(motion.body.contacts.foot_contacts), and a planted foot's ankle is held in place on the floor, never
below the foot's planted height, eased in and out over `plant_blend_s` (motion.body.planting.
planted_points: the held place's direction from the hip, the ankle keypoint's reach, so the knee keeps
its keypoint's bend); the leg is fitted to it as to any ankle. Live the
contacts would need the frames after them: not planted (said once). The seed's 15 DOF are not planted.
"""
from __future__ import annotations

import json

import numpy as np

from bus.node import Node, main
from bus.params import Param
from motion.body.full import LIVE_HOLD_S
from motion.body.planting import BLEND_S
from msgs import EffectorFrame, Flag, JointFrame
from msgs.types import BodyPoseFrame, KeypointFrame

from .common import (BLOCK_PARAM, CharacterSource, ClipBuffer, blocks, character_param, full_body_of, joint_frame,
                     point_inputs, point_names, sanitize_effectors)


def full_body_text(body) -> str:
    """BodyPoseFrame's `body` field: a motion.body.full.FullBody as JSON (full_body_of reads it back)."""
    return json.dumps({"full_body": body.to_dict()}, sort_keys=True)


def body_pose_frame(stamps, root_position, rotations, valid, flags, body_text: str) -> BodyPoseFrame:
    """A BodyPoseFrame of the humanoid joints (motion.body.full.HUMANOID_JOINTS) from arrays."""
    from motion.body.full import HUMANOID_JOINTS

    stamps = np.asarray(stamps, np.float64).reshape(-1)
    return BodyPoseFrame(stamp=float(stamps[0]) if len(stamps) else 0.0, joints=list(HUMANOID_JOINTS), stamps=stamps,
                         root_position=np.asarray(root_position, np.float64),
                         rotations=np.asarray(rotations, np.float64), valid=np.asarray(valid, bool),
                         flags=np.asarray(flags, np.uint8), body=body_text)


class IkSolver(Node):
    """Analytic inverse kinematics: the seed's 15 DOF, or the full body."""

    type_name = "ik_solver"
    inputs = {"effectors": EffectorFrame}
    outputs = {"joints": JointFrame, "body": BodyPoseFrame}
    params = {
        "character": character_param(),
        "body": Param(str, "full", "with keypoints in: the full body (full) or the seed's 15 DOF on the five "
                                   "effectors (seed); effectors in: always seed", ("full", "seed")),
        "hold_radius": Param(float, 0.0, "seed: hold θ1 while the target is this close to the base's vertical (m)"),
        "live": Param(bool, False, "solve each message as it comes (offline: the whole clip at its end)"),
        "limbs": Param(str, "fit", "full: each limb's middle joint and end nearest its middle and end keypoints, the "
                                   "lengths held (fit, least squares), its segments pointing at them (points), or "
                                   "reaching the end keypoint exactly (reach): motion.body.full.solve_full_body",
                       ("fit", "points", "reach")),
        # Off by default: on the Pose2Sim demo (a person bowing in place, the feet planted all the take)
        # the held ankles pulled the knees 2-14 mm (median) from the four cameras' (bench/RESULTS.md
        # "Planted feet"), against issue #27's "no worse than without contacts". The held reach's knee
        # cost is mended (keep_reach), but the held places still put the held-out dance's feet 4 mm
        # further from the truth on two pairs (bench/RESULTS.md "Planted feet: the knees' cost").
        "plant": Param(bool, False, "full, offline: hold a planted foot in place on the floor during its contacts "
                                    "(motion.body.planting.planted_points)"),
        "plant_blend_s": Param(float, BLEND_S, "plant: seconds the hold eases in and out over, centred on each contact's ends"),
        "warmup_s": Param(float, 2.0, "full, live, no full body in the messages: seconds measured before solving"),
        "max_hold_s": Param(float, LIVE_HOLD_S, "full, live: a frame whose hips are not seen holds the pelvis this "
                                                "long from the last that saw them, then has no pose "
                                                "(motion.body.full.solve_live)"),
        "block": BLOCK_PARAM,
    }

    @classmethod
    def input_types(cls, spec=None) -> dict:
        return point_inputs(spec)

    def setup(self) -> None:
        self.character = CharacterSource(self.p["character"])   # its body_text is passed on to the joints
        self.theta1 = np.full(4, np.nan)
        self.buf = ClipBuffer()
        self.scale = float("nan")
        self.names = None          # keypoints in: the K point names
        self.full = None           # the full body solved on (motion.body.full.FullBody), once known
        self._said_live = False    # plant, live: said once that nothing is planted
        self.last = None           # full, live: the last message's FullPose (solve_full_body's previous)
        self.root_seen = None      # full, live: the stamp its pelvis was last seen at (solve_live)

    def _full_mode(self) -> bool:
        return self.names is not None and self.p["body"] == "full"

    def _planted(self, stamps, pos, valid):
        """The positions with the ankles held where their foot is planted
        (`plant`, offline; the module docstring), the take unchanged otherwise or where the contacts
        cannot be found (said)."""
        if not self.p["plant"] or self.p["live"] or len(stamps) < 2:
            if self.p["plant"] and self.p["live"] and not self._said_live:
                self._said_live = True
                self.log.info("plant: live, the feet are not planted (a contact's hold needs the frames after it)")
            return pos
        from motion.body.contacts import ContactError
        from motion.body.planting import planted_points

        names = list(self.names)
        try:
            out, _, contacts, held = planted_points(stamps, pos, valid, names, self.p["plant_blend_s"])
        except ContactError as e:
            self.log.warning("plant: %s; the feet are not planted", e)
            return pos
        self.log.info("plant: the left and right foot held at %d and %d place(s) (contacts in %d and %d frames)",
                      len(held.anchors[0]), len(held.anchors[1]), *contacts.planted.sum(axis=0).tolist())
        return out

    # ---- seed -------------------------------------------------------------------------------
    def _solve(self, stamps, pos, valid) -> None:
        from motion.body.ik import solve_ik

        sol = solve_ik(pos, valid, self.character.get(self.log), self.theta1, hold_radius=self.p["hold_radius"])
        self.theta1 = np.where(np.isfinite(sol.theta1_last), sol.theta1_last, self.theta1)
        flags = np.where(sol.valid, Flag.OK, Flag.MISSING).astype(np.uint8)
        for i in range(4):
            flags[sol.unreachable[:, i], 3 + 3 * i: 6 + 3 * i] = Flag.UNREACHABLE
        for sl in blocks(len(stamps), 0 if self.p["live"] else self.p["block"]):
            self.publish("joints", joint_frame(stamps[sl], sol.joints[sl], sol.valid[sl], flags[sl], self.scale,
                                                 character=self.character.body_text))

    # ---- full -------------------------------------------------------------------------------
    def _full_body(self, pos, valid):
        """The full body to solve on: the messages' (the scaler's), else estimated from `pos` (said once)."""
        if self.full is None:
            self.full = full_body_of(self.character.body)
            if self.full is None:
                from motion.body.full import estimate_full_body

                self.full = estimate_full_body(pos, valid, self.names)
                self.log.info("no full body in the messages (no scaler upstream?): estimated over %d frames: %s",
                              len(pos), ", ".join(f"{k} {getattr(self.full, k):.3f}" for k in self.full.length_fields()))
            self.body_text = full_body_text(self.full)
        return self.full

    def _solve_full(self, stamps, pos, valid) -> None:
        from motion.body.full import solve_full_body, solve_live

        body = self._full_body(pos, valid)
        pos = self._planted(stamps, pos, valid)
        # Live, the previous message's pose carries on (a joint not solved here held from it, the
        # limbs' way of bending, the Euler branch): frame by frame as the whole take.
        if self.p["live"]:
            # the previous message's pose carried on while its pelvis is fresh (motion.body.full.solve_live)
            sol, self.root_seen = solve_live(pos, valid, stamps, body, self.names, self.last, self.root_seen,
                                             self.p["max_hold_s"], limbs=self.p["limbs"])
            if len(stamps):
                self.last = sol
        else:
            sol = solve_full_body(pos, valid, body, self.names, limbs=self.p["limbs"])
        rot, ok, flags = sol.rotations, np.asarray(sol.valid, bool), np.asarray(sol.flags, np.uint8)
        for sl in blocks(len(stamps), 0 if self.p["live"] else self.p["block"]):
            self.publish("body", body_pose_frame(stamps[sl], sol.root_position[sl], rot[sl], ok[sl], flags[sl],
                                                 self.body_text))

    # ---- stream -----------------------------------------------------------------------------
    def on_message(self, input_name: str, msg) -> None:
        pos, valid, _ = sanitize_effectors(msg)
        self.scale = msg.scale
        self.character.update(msg)
        if self.names is None and isinstance(msg, KeypointFrame):
            self.names = point_names(msg)
        stamps = np.asarray(msg.stamps, dtype=np.float64)
        if not self._full_mode():
            pos, valid = pos[:, :5], valid[:, :5]
        if not self.p["live"]:
            self.buf.add(stamps=stamps, positions=pos, valid=valid)
        elif not self._full_mode():
            self._solve(stamps, pos, valid)
        elif self.full is not None or full_body_of(self.character.body) is not None:
            self._solve_full(stamps, pos, valid)
        else:        # no body measured upstream: a warm-up here, then solved and published in order
            self.buf.add(stamps=stamps, positions=pos, valid=valid)
            t = self.buf.get("stamps")
            if len(t) and t[-1] - t[0] >= self.p["warmup_s"]:
                self._flush()

    def _flush(self) -> None:
        t, pos, valid = self.buf.get("stamps"), self.buf.get("positions"), self.buf.get("valid")
        self.buf = ClipBuffer()
        (self._solve_full if self._full_mode() else self._solve)(t, pos, valid)

    def on_end(self) -> None:
        if len(self.buf):
            self._flush()


if __name__ == "__main__":
    raise SystemExit(main(IkSolver))
