"""length_check: a hand or foot beyond its limb's reach (seed eq. 1), with a tolerance that knows
the noise (motion.body.lengths.clamp_limb_lengths).

Beyond the limb's full length by at most tol = `noise_sigmas` x the tracks' measured jitter (the
scaler measures it with the actor, motion.body.actor.noise_per_effector, and sends it in the body
description; never less than `min_tolerance_m`; `unknown_noise_tolerance_m` when no jitter was
measured, e.g. a named actor file): pulled onto the reach sphere, flag CLAMPED, still valid.
Farther: flag LENGTH, invalid, as the seed does. `character: auto` checks against the body in
the messages (the estimated actor, or the scaler's named character). Stateless per frame, so
live and offline are the same.

With whole-body keypoints in (`keypoints`, nodes.common.point_inputs), a hand or foot whose limb
base (shoulder, hip) is measured is judged from it (motion.body.lengths.clamp_limb_reach), the
others as above; and every bone as well (motion.body.lengths.check_bone_lengths: upper arms, forearms,
thighs, shins, the shoulders' and hips' widths against the full body in the messages, the take's
own): a bone off its length by more than `bone_tolerance` of it (and by more than the clamp
tolerance) rejects its far point (flag LENGTH, invalid), both points of a width; counted per bone
in the log at the end. With `facing_widths`, the hips whose left one lies on the person's right of
the facing from the nose and ears are rejected too (motion.body.lengths.widths_against_facing;
flag LENGTH, both), and a hip width off its length is judged by the same facing instead
(kept while the hips' line lies within `facing_width_deg` of the person's left, both rejected
beyond it; the hips' width is shorter than two landmarks' scatter: motion.body.lengths' docstring).
`facing_line_deg` > 0 (with `facing_widths`): the hips' line (`facing_lines` hips; or the shoulders' too) is
judged against the same facing whatever its length, both points rejected where it lies more than that from
the person's left (motion.body.lengths.widths_against_facing, FACING_LINE_DEG).
`width_tolerance_m`: a width (shoulders, hips) is off its length only by more than this as well
(motion.body.lengths.WIDTH_TOLERANCE_M; graphs/video.yaml sets it).
Published whole on `keypoints`, the five on `effectors`.
"""
from __future__ import annotations

import numpy as np

from bus.node import Node, main
from bus.params import Param
from motion.body.lengths import FACING_LINES, FACING_WIDTHS, HIP_FACING_DEG
from msgs import EffectorFrame, Flag

from .common import (POINT_OUTPUTS, CharacterSource, character_param, full_body_of, point_inputs, point_names,
                     publish_effector_blocks, sanitize_effectors)


class LengthCheck(Node):
    """Limb-length limits on the scaled end-effectors."""

    type_name = "length_check"
    inputs = {"effectors": EffectorFrame}
    outputs = POINT_OUTPUTS
    params = {
        "character": character_param(),
        "noise_sigmas": Param(float, 3.0, "clamp (not reject) up to this many sigma of the measured jitter"),
        "min_tolerance_m": Param(float, 0.005, "the smallest clamp tolerance (m)"),
        "unknown_noise_tolerance_m": Param(float, 0.03, "the clamp tolerance when no jitter was measured (m)"),
        "bone_tolerance": Param(float, 0.25, "keypoints: a bone off its length by more than this fraction of it "
                                             "rejects its far point"),
        "facing_widths": Param(bool, False, "keypoints: reject the hips where the left one lies on the person's "
                                            "right of the facing from the nose and ears "
                                            "(motion.body.lengths.widths_against_facing)"),
        "facing_width_deg": Param(float, HIP_FACING_DEG, "keypoints, with facing_widths: a hip width off its "
                                                         "length is kept while the hips' line lies within this "
                                                         "of the person's left (degrees)"),
        "facing_line_deg": Param(float, 0.0, "keypoints, with facing_widths, > 0: a width's line (facing_lines) lying "
                                              "more than this from the person's left of the facing rejects both its "
                                              "points, whatever its length (motion.body.lengths.FACING_LINE_DEG; 0: "
                                              "the hips alone, crossed beyond 90 degrees)"),
        "facing_lines": Param(str, "hips", "keypoints, with facing_line_deg > 0: the widths whose line is judged",
                              ("hips", "shoulders,hips")),
        "width_tolerance_m": Param(float, 0.0, "keypoints: a width (shoulders, hips) is off its length only by "
                                               "more than this as well (m; 0: the fraction alone; motion.body.lengths."
                                               "WIDTH_TOLERANCE_M)"),
    }

    @classmethod
    def input_types(cls, spec=None) -> dict:
        return point_inputs(spec)

    def setup(self) -> None:
        self.character = CharacterSource(self.p["character"])
        self.bones_text, self.bones = "", None    # the full body's bone lengths, per body text
        self.bone_rejections: dict[str, int] = {}
        self.facing_rejections = 0                # frames whose hips lay crossed against the facing
        self.said_no_bones = False
        for k in ("noise_sigmas", "min_tolerance_m", "unknown_noise_tolerance_m", "bone_tolerance", "facing_width_deg",
                  "width_tolerance_m", "facing_line_deg"):
            if not (np.isfinite(self.p[k]) and self.p[k] >= 0):
                raise ValueError(f"{k}: expected a number >= 0, got {self.p[k]!r}")
        if self.p["facing_line_deg"] > 180:
            raise ValueError(f"facing_line_deg: expected degrees 0-180, got {self.p['facing_line_deg']!r}")
        # the widths judged against the facing and how far their line may turn: 0, the hips crossed (90)
        turned = self.p["facing_line_deg"] > 0
        self.lines = FACING_LINES if turned and self.p["facing_lines"] == "shoulders,hips" else FACING_WIDTHS
        self.line_deg = self.p["facing_line_deg"] if turned else 90.0

    def tolerance_m(self, msg) -> float:
        """The clamp tolerance for `msg` (after self.character.update(msg), which parsed its body once)."""
        from motion.body.lengths import clamp_tolerance

        body = self.character.body if msg.character else None
        noise = body["noise_m"] if body is not None else float("nan")
        return clamp_tolerance(noise, self.p["noise_sigmas"], self.p["min_tolerance_m"],
                               self.p["unknown_noise_tolerance_m"])

    def _bone_lengths(self) -> dict | None:
        """The bone lengths of the full body in the last body text (None: it carries none)."""
        if self.character.body_text != self.bones_text:
            from motion.body.lengths import bone_lengths_of_body

            full = full_body_of(self.character.body)
            self.bones_text, self.bones = self.character.body_text, None if full is None else bone_lengths_of_body(full)
        return self.bones

    def on_message(self, input_name: str, msg: EffectorFrame) -> None:
        from motion.body.lengths import check_bone_lengths, clamp_limb_lengths, clamp_limb_reach, widths_against_facing

        self.character.update(msg)
        names = point_names(msg)
        pos, valid, flags = sanitize_effectors(msg)
        tol = self.tolerance_m(msg)
        bones = None
        if names is not None:
            bones = self._bone_lengths()
            if bones is None and not self.said_no_bones:
                self.log.warning("keypoints without a full body in the messages (no scaler upstream?): "
                                 "the bones are not checked")
                self.said_no_bones = True
        # A limb whose base keypoint is measured is judged from it (and its bones), not by the seed's
        # head model, which knows no turn or lean of the trunk.
        by_seed = valid[:, :5].copy()
        if bones is not None:
            pos, near, far, judged = clamp_limb_reach(pos, valid, names, bones, tol, self.p["bone_tolerance"])
            flags[far], flags[near] = Flag.LENGTH, Flag.CLAMPED
            valid &= ~far
            by_seed[:, 1:] &= ~judged
        pos5, clamped, bad = clamp_limb_lengths(pos[:, :5], by_seed, self.character.get(self.log), tol)
        pos[:, :5] = pos5
        flags[:, :5][bad] = Flag.LENGTH
        flags[:, :5][clamped] = Flag.CLAMPED
        valid[:, :5] &= ~bad
        if bones is not None:
            off, counts = check_bone_lengths(pos, valid, names, bones, self.p["bone_tolerance"], tol,
                                             self.p["facing_width_deg"] if self.p["facing_widths"] else None,
                                             self.p["width_tolerance_m"])
            flags[off] = Flag.LENGTH
            valid &= ~off
            for k, v in counts.items():
                self.bone_rejections[k] = self.bone_rejections.get(k, 0) + v
        if names is not None and self.p["facing_widths"]:
            crossed = widths_against_facing(pos, valid, names, self.lines, self.line_deg)
            flags[crossed] = Flag.LENGTH
            valid &= ~crossed
            self.facing_rejections += int(crossed.any(axis=1).sum())
        publish_effector_blocks(self, "effectors", 0, np.asarray(msg.stamps), pos, valid, msg.confidence, flags,
                                msg.scale, msg.source, msg.character, names)

    def on_end(self) -> None:
        if self.bone_rejections:
            self.log.info("bones off their length (far point rejected): %s",
                          ", ".join(f"{k} {v}" for k, v in self.bone_rejections.items()))
        if self.facing_rejections:
            self.log.info("%s against the facing (both rejected): %d frames",
                          f"{self.p['facing_lines']} turned" if self.p["facing_line_deg"] > 0 else "hips crossed",
                          self.facing_rejections)


if __name__ == "__main__":
    raise SystemExit(main(LengthCheck))
