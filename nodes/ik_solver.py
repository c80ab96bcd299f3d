"""ik_solver: the seed's closed-form IK per limb (motion.ik), end-effectors -> 15 joint values.

θ1 continuity is carried across messages (the last θ1 per limb is the node's state), so a
stream cut into blocks gives the same angles as the whole clip. An unreachable target gives the
straight limb towards it, flagged UNREACHABLE (still valid).
"""
from __future__ import annotations

import numpy as np

from bus.node import Node, main
from bus.params import Param
from msgs import EffectorFrame, Flag, JointFrame

from .common import DEFAULT_CHARACTER, joint_frame, load_character, sanitize_effectors


class IkSolver(Node):
    """Analytic inverse kinematics: shoulder/hip 2 DOF, elbow/knee 1 DOF."""

    type_name = "ik_solver"
    inputs = {"effectors": EffectorFrame}
    outputs = {"joints": JointFrame}
    params = {
        "character": Param(str, DEFAULT_CHARACTER, "character YAML"),
        "hold_radius": Param(float, 0.0, "hold θ1 while the target is this close to the base's vertical (m)"),
    }

    def setup(self) -> None:
        self.character = load_character(self.p["character"])
        self.theta1 = np.full(4, np.nan)

    def on_message(self, input_name: str, msg: EffectorFrame) -> None:
        from motion.ik import solve_ik

        pos, valid, _ = sanitize_effectors(msg)
        sol = solve_ik(pos, valid, self.character, self.theta1, hold_radius=self.p["hold_radius"])
        self.theta1 = np.where(np.isfinite(sol.theta1_last), sol.theta1_last, self.theta1)
        flags = np.where(sol.valid, Flag.OK, Flag.MISSING).astype(np.uint8)
        for i in range(4):
            flags[sol.unreachable[:, i], 3 + 3 * i: 6 + 3 * i] = Flag.UNREACHABLE
        self.publish("joints", joint_frame(msg.stamps, sol.joints, sol.valid, flags, msg.scale))


if __name__ == "__main__":
    raise SystemExit(main(IkSolver))
