"""ik_solver: the seed's closed-form IK per limb (motion.body.ik), end-effectors -> 15 joint values.

θ1 is kept continuous along the stream (motion.body.ik picks each frame's branch nearest the
previous frame's θ1). Offline (default) the node solves the whole clip in one call at end of
stream, so its output is bit-identical whatever the block size of its input. Live it solves each
message as it comes and carries the last θ1 per limb to the next one (the same angles to
rounding, ~1e-13°). An unreachable target gives the straight limb towards it, flagged
UNREACHABLE (still valid). `character: auto` (the default) solves for the body in the messages
(the scaler's estimate of the actor, or its named character) and passes that body on in each
JointFrame's `character` field.
"""
from __future__ import annotations

import numpy as np

from bus.node import Node, main
from bus.params import Param
from msgs import EffectorFrame, Flag, JointFrame

from .common import BLOCK_PARAM, CharacterSource, ClipBuffer, blocks, character_param, joint_frame, sanitize_effectors


class IkSolver(Node):
    """Analytic inverse kinematics: shoulder/hip 2 DOF, elbow/knee 1 DOF."""

    type_name = "ik_solver"
    inputs = {"effectors": EffectorFrame}
    outputs = {"joints": JointFrame}
    params = {
        "character": character_param(),
        "hold_radius": Param(float, 0.0, "hold θ1 while the target is this close to the base's vertical (m)"),
        "live": Param(bool, False, "solve each message as it comes (offline: the whole clip at its end)"),
        "block": BLOCK_PARAM,
    }

    def setup(self) -> None:
        self.character = CharacterSource(self.p["character"])   # its body_text is passed on to the joints
        self.theta1 = np.full(4, np.nan)
        self.buf = ClipBuffer()
        self.scale = float("nan")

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

    def on_message(self, input_name: str, msg: EffectorFrame) -> None:
        pos, valid, _ = sanitize_effectors(msg)
        self.scale = msg.scale
        self.character.update(msg)
        if self.p["live"]:
            self._solve(np.asarray(msg.stamps, dtype=np.float64), pos, valid)
        else:
            self.buf.add(stamps=msg.stamps, positions=pos, valid=valid)

    def on_end(self) -> None:
        if not self.p["live"] and len(self.buf):
            self._solve(self.buf.get("stamps"), self.buf.get("positions"), self.buf.get("valid"))


if __name__ == "__main__":
    raise SystemExit(main(IkSolver))
