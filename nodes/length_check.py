"""length_check: a hand or foot beyond its limb's reach (seed eq. 1), with a tolerance that knows
the noise (motion.body.lengths.clamp_limb_lengths).

Beyond the limb's full length by at most tol = `noise_sigmas` x the tracks' measured jitter (the
scaler measures it with the actor, motion.body.actor.noise_per_effector, and sends it in the body
description; never less than `min_tolerance_m`; `unknown_noise_tolerance_m` when no jitter was
measured, e.g. a named actor file): pulled onto the reach sphere, flag CLAMPED, still valid.
Farther: flag LENGTH, invalid, as the seed does. `character: auto` checks against the body in
the messages (the estimated actor, or the scaler's named character). Stateless per frame, so
live and offline are the same.
"""
from __future__ import annotations

import numpy as np

from bus.node import Node, main
from bus.params import Param
from msgs import EffectorFrame, Flag

from .common import CharacterSource, character_param, effector_frame, sanitize_effectors


class LengthCheck(Node):
    """Limb-length limits on the scaled end-effectors."""

    type_name = "length_check"
    inputs = {"effectors": EffectorFrame}
    outputs = {"effectors": EffectorFrame}
    params = {
        "character": character_param(),
        "noise_sigmas": Param(float, 3.0, "clamp (not reject) up to this many sigma of the measured jitter"),
        "min_tolerance_m": Param(float, 0.005, "the smallest clamp tolerance (m)"),
        "unknown_noise_tolerance_m": Param(float, 0.03, "the clamp tolerance when no jitter was measured (m)"),
    }

    def setup(self) -> None:
        self.character = CharacterSource(self.p["character"])
        for k in ("noise_sigmas", "min_tolerance_m", "unknown_noise_tolerance_m"):
            if not (np.isfinite(self.p[k]) and self.p[k] >= 0):
                raise ValueError(f"{k}: expected a number >= 0, got {self.p[k]!r}")

    def tolerance_m(self, msg) -> float:
        """The clamp tolerance for `msg` (after self.character.update(msg), which parsed its body once)."""
        from motion.body.lengths import clamp_tolerance

        body = self.character.body if msg.character else None
        noise = body["noise_m"] if body is not None else float("nan")
        return clamp_tolerance(noise, self.p["noise_sigmas"], self.p["min_tolerance_m"],
                               self.p["unknown_noise_tolerance_m"])

    def on_message(self, input_name: str, msg: EffectorFrame) -> None:
        from motion.body.lengths import clamp_limb_lengths

        self.character.update(msg)
        pos, valid, flags = sanitize_effectors(msg)
        pos, clamped, bad = clamp_limb_lengths(pos, valid, self.character.get(self.log), self.tolerance_m(msg))
        flags[bad] = Flag.LENGTH
        flags[clamped] = Flag.CLAMPED
        self.publish("effectors", effector_frame(msg.stamps, pos, valid & ~bad, msg.confidence, flags, msg.scale,
                                                 msg.source, msg.character))


if __name__ == "__main__":
    raise SystemExit(main(LengthCheck))
