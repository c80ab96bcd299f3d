"""scaler: the actor's body from the capture (motion.body.actor), and the actor scaled or retargeted
onto the character (motion.body.scaling, motion.body.retarget). The node decodes, keeps the take's
state (the buffer, the warm-up, what is fixed once known) and publishes; the estimates are motion's.

`character: auto` (the default): the character IS the actor, its body estimated from the tracks
(offline over the whole clip; live from a warm-up of `warmup_s` seconds, whose frames are held back
until the estimate exists, then fixed for the take; `actor: actor.yaml` from an earlier take skips
it); the positions leave unchanged, scale 1. A named character (`character: hero.yaml`): scale =
character head_height / actor head height, and `retarget` limbs (the default: each hand and foot at
the same fraction of the character's limb), pose (the actor's joint angles on the character) or
head_height (the seed's pure scaling) (motion.body.retarget.onto_character). `actor_head_height` > 0
gives the actor's height instead of measuring it (without an actor file: head_height scaling).

`heading: auto` turns the take about +Y to face +Z (motion.body.model.facing_rotation, from the
hands' and feet's left-right; offline the whole clip, live the warm-up, then fixed) before the body
is estimated; `keep` (the default) leaves the world as it is. The angle travels as `heading_deg`.

`floor: feet` puts the floor under the planted feet (motion.body.contacts.floor_under_feet: the heels
and toes lowered by the `soles` model where the keypoints have them, else the ankles by the actor's
ankle height; `floor_up`: a calibration file whose cameras' level holds a tilt the feet do not
determine, motion.body.contacts.cameras_up) and moves the take so that it is Y = 0, after the
heading; `calibration` (the default) keeps the world's floor. The body text's `floor`
(motion.body.contacts.floor_record) says which (bench/RESULTS.md, issue #27).

A take too short or too sparse for part of the body (issue #17) still becomes a character: the
estimate takes a prior scaled by what was measured (motion.body.actor.estimate_actor, partial), each
field carried as measured or assumed (`actor_fields`), and a fault (exit status 3) names the limbs; a
hand or foot never seen stays missing in every frame. Fewer than motion.body.actor.min_head_frames
frames of the head: no body. No frame seeing both hands or both feet: the world's heading (a fault).

`joint_centres: auto` (the default) moves the hip and knee keypoints from the pose detector's
landmarks to the joints' centres (motion.body.joint_centres: offline on the take's pelvis over
`pelvis_window` frames, take_joint_centres; live frame by frame, LegTrack.joint_centres) before
anything is measured on them: `mediapipe` for points from triangulate's `pose`, `exact` (as they
are) for any other source; either forces one. The model's name travels as `joint_centres`
(bench/RESULTS.md, issue #25).

Whole-body keypoints in (`keypoints`, nodes.common.point_inputs): the heading and the actor come from
their five effectors, every point is turned alike, and the full body's bone lengths are measured with
the actor (motion.body.full.estimate_full_body) or taken from the actor file's `full_body:`; they
travel in the body text (`full_body`). With a named character every point is scaled alike. Published
whole on `keypoints`, the five on `effectors`.

Every message leaves with the body it is on in its `character` field (nodes.common.body_json: the
character, the actor estimate, the tracks' jitter in the character's metres, the retarget mode),
which the later stages with `character: auto` use.
"""
from __future__ import annotations

import numpy as np

from bus.node import Node, main
from bus.params import Param
from msgs import EffectorFrame

from motion.body.model import EFFECTORS

from .common import (AUTO, BLOCK_PARAM, POINT_OUTPUTS, SOLES_PARAM, ClipBuffer, body_json, character_param, load_character,
                     load_full_body, point_inputs, point_names, publish_effector_blocks,
                     sanitize_effectors)


# Live: a warm-up too sparse for the body is tried again after this much more of the stream (each
# try reads the whole buffer).
RETRY_S = 0.5
# Live: when the warm-up ends mid-stream, its frames grabbed longer ago than this are not streamed
# on. Released at once, the 2-4 s of warm-up were a backlog the later stages, no faster than the
# cameras, never caught up on: every pose after it came that late (4.9 s at the first pose of the
# walk played as cameras, bench/RESULTS.md "Live: the warm-up's backlog"). This much is kept for
# the later stages' windows (outlier_filter's, the live spline's history).
WARMUP_STREAM_S = 0.5


class Scaler(Node):
    """The actor's body, and actor-to-character scaling or retargeting."""

    type_name = "scaler"
    inputs = {"effectors": EffectorFrame}
    outputs = POINT_OUTPUTS

    @classmethod
    def input_types(cls, spec=None) -> dict:
        return point_inputs(spec)
    params = {
        "character": character_param("character YAML, or auto: the actor's own body estimated from the tracks"),
        "retarget": Param(str, "limbs", "a named character: per-limb reach (limbs), the actor's joint angles (pose) "
                          "or the seed's scaling (head_height)", ("limbs", "pose", "head_height")),
        "actor": Param(str, "", "the actor's body (a character YAML, e.g. an earlier take's actor.yaml): no estimate"),
        "live": Param(bool, False, "estimate from a warm-up window instead of the whole clip"),
        "warmup_s": Param(float, 2.0, "live: seconds of warm-up"),
        "actor_head_height": Param(float, 0.0, "if > 0, use this actor head height (m) instead of estimating"),
        "heading": Param(str, "keep", "keep the world's heading, or auto: turn the take about +Y so the person "
                                      "faces +Z", ("keep", "auto")),
        "floor": Param(str, "calibration", "keep the calibration's floor, or feet: put the floor under the planted "
                                           "feet (offset and tilt removed)", ("calibration", "feet")),
        "floor_up": Param(str, "calibration", "floor feet: where a tilt the feet do not determine is held near: "
                          "calibration (its +Y), or a calibration file whose cameras' image rows are level "
                          "(motion.body.contacts.cameras_up: a world raised or tilted)"),
        "soles": SOLES_PARAM,
        "joint_centres": Param(str, "auto", "hips and knees moved from the detector's landmarks to the joint centres: "
                               "auto (mediapipe for the pose detector's points, else exact), mediapipe, exact (as they are)",
                               ("auto", "mediapipe", "exact")),
        "pelvis_window": Param(int, -1, "offline, joint centres: the hips' line the pelvis frame is built on averaged "
                               "over this many frames (1: each frame's own; -1: motion.body.joint_centres.PELVIS_WINDOW_FRAMES)"),
        "block": BLOCK_PARAM,
    }

    def setup(self) -> None:
        self.named = None if self.p["character"] == AUTO else load_character(self.p["character"])
        self.buf = ClipBuffer()
        self.actor = load_character(self.p["actor"]) if self.p["actor"] else None
        # keypoints in: the full body's bone lengths (motion.body.full.FullBody), the actor file's
        # `full_body:` or estimated with the actor's body (over the take, or the warm-up live)
        self.full_body = load_full_body(self.p["actor"]) if self.p["actor"] else None
        self.names = None
        if self.actor is not None and self.p["actor_head_height"] > 0:
            from dataclasses import replace

            self.actor = replace(self.actor, head_height=self.p["actor_head_height"])
        self.noise = float("nan")
        self.R = None             # heading auto: the turn about +Y, once known
        self.heading_deg = float("nan")
        self.floor = None         # floor feet: the plane moved to Y = 0, once known (motion.body.contacts.FloorPlane)
        self.floor_text = {"from": "calibration"}
        self.floor_up = self._cameras_up() if self.p["floor_up"] != "calibration" else None
        self.theta1 = None        # retarget pose: the IK's θ1 per limb, carried along the stream
        self.ready = False
        self.actor_fields = None  # field -> measured / assumed, once the body is estimated
        self.centres = None       # the joint-centre model of the points' source, once seen (before _prepare: an actor prepares at setup)
        self.centres_moved = np.zeros(2, int)   # hip/knee points moved, of those given
        self.legs = None        # live, joint centres: the landmarks' thighs and last shin seen (motion.body.joint_centres.LegTrack)
        if self.actor is not None or (self.named is not None and self.p["actor_head_height"] > 0):
            self._prepare()
        self.source = ""
        self.estimate_error = None
        self.next_try = -np.inf
        self.flushing = False     # at the end of the stream: the take is all there is

    def _prepare(self) -> None:
        """Fix the scale, the retarget and the body text for the take (the actor is known)."""
        from motion.body.retarget import noise_on_character, retarget_plan

        self.character, self.scale, self.mode = retarget_plan(self.named, self.actor, self.p["actor_head_height"],
                                                              self.p["retarget"], whole_body=self.names is not None)
        if self.named is not None and self.mode != self.p["retarget"]:
            self.log.warning("retarget: %s: head_height scaling", "the whole body's points are scaled alike "
                             "(no per-limb retarget of the full body)" if self.names is not None else
                             "the actor's limbs are not known (actor_head_height without an actor file)")
        noise = noise_on_character(self.noise, self.actor, self.named, self.scale, self.mode)
        full = None if self.full_body is None or self.names is None else self.full_body.scaled(self.scale)
        self.body = body_json(self.character, self.actor, noise, self.mode or AUTO, self.heading_deg,
                              actor_fields=self.actor_fields, full_body=full, floor=self.floor_text,
                              joint_centres=None if self.centres is None else self.centres.name)
        self.ready = True

    def _heading_known(self) -> bool:
        return self.p["heading"] == "keep" or self.R is not None

    def _world_known(self) -> bool:
        """The take's world is fixed: its heading and (floor feet) its floor."""
        return self._heading_known() and (self.p["floor"] != "feet" or self.floor is not None)

    def _turn(self, pos):
        """The positions turned to face +Z (heading auto, once known) and put on the floor found under
        the feet (floor feet, once known), else as they are."""
        pos = pos if self.R is None else pos @ self.R.T
        return pos if self.floor is None else self.floor.leveled(pos)

    def _cameras_up(self) -> np.ndarray:
        """floor_up: the up the calibration file's cameras' image rows are level to (every camera of it)."""
        from motion.body.contacts import cameras_up
        from motion.capture.multiview import load_camera_group

        try:
            return cameras_up([c.R[0] for c in load_camera_group(self.p["floor_up"]).cameras])
        except (OSError, ValueError, KeyError) as e:      # ContactError is a ValueError
            raise ValueError(f"floor_up: {self.p['floor_up']}: {e}") from e

    def _estimate_floor(self, t, pos, valid) -> None:
        """floor feet: the floor under the buffered take's planted feet (`pos` turned by the heading;
        motion.body.contacts.floor_under_feet), held from then on; none keeps the calibration's (a fault)."""
        from motion.body.contacts import (DEFAULT_ANKLE_HEIGHT_M, SOLE_MODELS, ContactError, FloorPlane,
                                          describe_floor, floor_record, floor_under_feet)

        if self.p["floor"] != "feet" or self.floor is not None:
            return
        ankle = self.actor.ankle_height() if self.actor is not None else DEFAULT_ANKLE_HEIGHT_M
        model = SOLE_MODELS[self.p["soles"]]
        up = None if self.floor_up is None else (self.floor_up if self.R is None else self.R @ self.floor_up)
        try:
            self.floor = floor_under_feet(t, pos, valid, self.names or EFFECTORS, ankle, model, up)
        except ContactError as e:
            self.floor = FloorPlane.level()
            self.floor_text = {"from": "calibration", "offset_m": 0.0, "tilt_deg": 0.0}
            self.fault(f"floor: no floor under the feet ({e}); the calibration's floor is kept")
            return
        up_from = "calibration" if self.floor_up is None else "cameras"
        self.floor_text = floor_record(self.floor, model, ankle, up_from)
        self.log.info("floor: %s", describe_floor(self.floor, model, ankle, up_from))
        if self.ready:          # a known actor: only the body text changes
            self._prepare()

    def _estimate_heading(self, pos, valid) -> None:
        """heading auto: the turn that makes the buffered take face +Z (fixed from then on)."""
        from motion.body.actor import ActorError
        from motion.body.model import facing_rotation, heading_deg

        if self._heading_known():
            return
        try:
            self.R = facing_rotation(pos, valid)
        except ValueError as e:
            if self.p["live"] and not self.flushing:
                raise ActorError(f"heading: {e} (no frame sees both hands or both feet)") from None
            # the whole take has no pair to face by: the world's heading is kept, and said
            self.R = np.eye(3)
            self.fault(f"heading: no frame of the take sees both hands or both feet; the world's heading is "
                       f"kept (the person may not face +Z) ({e})")
            return
        self.heading_deg = heading_deg(self.R)
        self.log.info("heading: the take is turned by %.1f deg about +Y to face +Z", self.heading_deg)
        if self.ready:          # a known actor: only the body text changes
            self._prepare()

    def _estimate(self, t, pos, valid) -> None:
        """The actor's body from the buffered take (`pos` already turned by the heading): the live
        warm-up waits for every limb; the whole take (or the end of a live one) takes what it has,
        a prior scaled by what was measured for what it has too few frames of (motion.body.actor);
        with keypoints also the full body's bone lengths (motion.body.full.estimate_full_body)."""
        from motion.body.actor import ActorError, assumed_fields, body_shortfall, estimate_actor

        if self.names is not None and self.full_body is None:
            from motion.body.full import FullBodyError, estimate_full_body

            try:
                self.full_body = estimate_full_body(pos, valid, self.names)
            except FullBodyError as e:
                raise ActorError(f"the full body: {e}") from None
            self.log.info("full body: %s", self.full_body.describe())
        if self.actor is not None:       # known (an actor file): only the full body was missing
            self._prepare()
            return
        h = self.p["actor_head_height"] if self.p["actor_head_height"] > 0 else None
        est = estimate_actor(t, pos[:, :5], valid[:, :5], head_height=h, partial=self.flushing or not self.p["live"])
        self.actor = est.character
        self.actor_fields, self.noise = est.fields(), est.jitter_m
        self._prepare()
        self.log.info("actor: %s; jitter %.1f mm -> scale %.4f, retarget %s",
                      ", ".join(f"{k} {v:.3f} ({self.actor_fields[k]})" for k, v in self.actor.to_dict().items()),
                      1000 * self.noise, self.scale, self.mode or "none (character auto)")
        for k in assumed_fields(est.measured):
            self.log.info("actor %s %s", k, est.measured[k])
        shortfall, never = body_shortfall(est, valid)
        if shortfall:
            self.fault("body: " + shortfall, effectors=never)

    def _publish(self, t, pos, valid, conf, flags) -> None:
        """Publish the actor's positions (`pos` already turned by the heading) on the character."""
        from motion.body.retarget import onto_character

        out, self.theta1 = onto_character(pos, self.actor, self.named, self.mode, self.scale, self.theta1)
        publish_effector_blocks(self, "effectors", 1 if self.p["live"] else self.p["block"], t, out, valid, conf,
                                flags, self.scale, self.source, self.body, self.names)

    def _joint_centres(self, pos, valid):
        """Keypoints in: the hips and knees moved to the joint centres of the points' source's model (live:
        each frame's own; offline: the take's pelvis over the frames given, the whole take where buffered)."""
        from motion.body.joint_centres import (NEEDED, PELVIS_WINDOW_FRAMES, LegTrack, hips_and_knees_given,
                                               model_for_source, take_joint_centres)

        if self.names is None or not set(NEEDED) <= set(self.names):
            return pos
        if self.centres is None:
            self.centres = model_for_source(self.p["joint_centres"], self.source)
            self.log.info("joint centres: %s (points from %r)%s", self.centres.name, self.source,
                          "" if self.centres.identity else
                          f": hips moved by {self.centres.hip} (outward, up, forward), knees by {self.centres.knee} "
                          "(along the shin, forward, outward) thigh lengths from the landmarks")
            if self.ready:
                self._prepare()
        if self.p["live"]:
            self.legs = self.legs or LegTrack()
            pos, moved = self.legs.joint_centres(pos, valid, self.names, self.centres)
        else:
            window = self.p["pelvis_window"] if self.p["pelvis_window"] > 0 else PELVIS_WINDOW_FRAMES
            pos, moved = take_joint_centres(pos, valid, self.names, self.centres, window=window)
        self.centres_moved += [int(moved.sum()), hips_and_knees_given(valid, self.names)]
        return pos

    def on_message(self, input_name: str, msg: EffectorFrame) -> None:
        pos, valid, flags = sanitize_effectors(msg)
        self.source = msg.source
        if self.names is None and point_names(msg) is not None:
            self.names = point_names(msg)
            if self.ready and self.full_body is None:
                self.ready = False        # the actor file has no full_body: measured with the heading/warm-up
            elif self.ready:
                self._prepare()           # the body text gains the file's full body
        if self.p["live"] or (self.ready and self._world_known()):
            pos = self._joint_centres(pos, valid)     # offline, buffered: over the whole take at the flush
        if self.ready and self._world_known():
            self._publish(msg.stamps, self._turn(pos), valid, msg.confidence, flags)
            return
        if len(msg.stamps) == 0:
            return
        if not len(self.buf):
            self.warmup_start = float(msg.stamps[0])
        self.buf.add(stamps=msg.stamps, positions=pos, valid=valid, flags=flags, confidence=msg.confidence)
        now = float(msg.stamps[-1])
        if self.p["live"] and now - self.warmup_start >= self.p["warmup_s"] and now >= self.next_try:
            from motion.body.actor import ActorError

            try:
                self._flush_buffer()
            except ActorError as e:      # not enough seen yet: keep warming up (said once)
                if self.estimate_error is None:
                    self.log.warning("warm-up goes on: %s", e)
                self.estimate_error = e
                self.next_try = now + RETRY_S
                return

    def _flush_buffer(self) -> None:
        t, pos, valid = self.buf.get("stamps"), self.buf.get("positions"), self.buf.get("valid")
        if not self.p["live"]:
            pos = self._joint_centres(pos, valid)     # the take's own pelvis, over every frame held
        self._estimate_heading(pos, valid)
        self._estimate_floor(t, pos if self.R is None else pos @ self.R.T, valid)
        pos = self._turn(pos)          # turned once, for the estimate and the output both
        if not self.ready:
            self._estimate(t, pos, valid)
        keep = self._streamed(t)
        self._publish(t[keep], pos[keep], valid[keep], self.buf.get("confidence")[keep], self.buf.get("flags")[keep])
        self.buf = ClipBuffer()

    def _streamed(self, t: np.ndarray) -> np.ndarray:
        """The held frames published on: all of them offline, at the end of a live take and without a
        capture clock (a replay, frames fed flat out); live, those grabbed within WARMUP_STREAM_S."""
        import time

        keep = np.ones(len(t), bool)
        clock = self.capture_clock() if self.p["live"] and not self.flushing else None
        if clock is None or not len(t):
            return keep
        grabbed = clock["origin"] + t / clock["speed"]
        keep = grabbed >= time.monotonic() - WARMUP_STREAM_S
        keep[-1] = True
        if not keep.all():
            self.log.info("live: the warm-up's first %d frame(s) (%.2f-%.2f s of the take) not streamed on, %.1f s old "
                          "when the body was measured: the poses and the take's outputs start at %.2f s",
                          int((~keep).sum()), t[0], t[~keep][-1], time.monotonic() - grabbed[0], t[keep][0])
        return keep

    def on_end(self) -> None:
        from motion.body.actor import ActorError

        if self.centres is not None and not self.centres.identity:
            moved, given = self.centres_moved
            self.log.info("joint centres: %d of the %d hip and knee points given moved (the rest lacked a hip, "
                          "knee or ankle the model reads, and are as the detector gave them)", moved, given)
        if not len(self.buf):
            return
        self.flushing = True
        try:
            self._flush_buffer()
        except ActorError as e:
            # bad input, not a bug: said plainly, nothing published, and the node fails (the clip is lost)
            raise ActorError(f"the actor's body cannot be estimated from this clip: {e} (or give the body: --set "
                             "scaler.actor=FILE, a character YAML)") from None


if __name__ == "__main__":
    raise SystemExit(main(Scaler))
