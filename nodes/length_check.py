"""length_check: marks a hand or foot farther from its limb base than the limb reaches (seed eq. 1).

Stateless per frame, so live and offline are the same. Flags LENGTH on the rejected effector.
"""
from __future__ import annotations

from bus.node import Node, main
from bus.params import Param
from msgs import EffectorFrame, Flag

from .common import DEFAULT_CHARACTER, effector_frame, load_character, sanitize_effectors


class LengthCheck(Node):
    """Limb-length limits on the scaled end-effectors."""

    type_name = "length_check"
    inputs = {"effectors": EffectorFrame}
    outputs = {"effectors": EffectorFrame}
    params = {
        "character": Param(str, DEFAULT_CHARACTER, "character YAML"),
        "tolerance": Param(float, 0.05, "allowed excess over the limb's length, as a fraction"),
    }

    def setup(self) -> None:
        self.character = load_character(self.p["character"])

    def on_message(self, input_name: str, msg: EffectorFrame) -> None:
        from motion.lengths import check_limb_lengths

        pos, valid, flags = sanitize_effectors(msg)
        bad = check_limb_lengths(pos, valid, self.character, tolerance=self.p["tolerance"])
        flags[bad] = Flag.LENGTH
        self.publish("effectors", effector_frame(msg.stamps, pos, valid & ~bad, msg.confidence, flags, msg.scale,
                                                 msg.source))


if __name__ == "__main__":
    raise SystemExit(main(LengthCheck))
