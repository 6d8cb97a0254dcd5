"""ik_solver: reference_pose -> joint_command with the continuity-aware analytic IK.

Topics
  reference_pose  geometry_msgs/PoseStamped  (in)
  joint_command   sensor_msgs/JointState     (out) joint_1..joint_6, rad, the reference's stamp
  diagnostics     diagnostic_msgs/DiagnosticArray  refusals by reason, once a second
A pose that is NaN, not a unit quaternion, in another frame, unreachable, or whose
solution would jump more than max_step_rad from the previous command publishes
nothing for that sample; it is counted, logged and reported, and the node goes on.
"""

from __future__ import annotations

import math
import sys

from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

import vs6577_kinematics as kin
from vs6577_common import cdr
from vs6577_common.nodes.base import VsNode
from vs6577_common.nodes.diagnostics import Diagnostics
from vs6577_common.nodes.qos import STREAM_QOS
from vs6577_common.nodes.runtime import run_node
from vs6577_common.params import Param, ParameterError
from vs6577_common.topics import JOINT_COMMAND, REFERENCE_POSE
from vs6577_kinematics.model import JOINT_NAMES, finite
from vs6577_kinematics.nodes.arm import ROBOT_MODEL, robot_model
from vs6577_kinematics.pose import rows_of_pose


class IkSolver(VsNode):
    NAME = "ik_solver"
    PARAMS = (
        Param(
            "max_step_rad",
            0.5,
            "largest joint change allowed between consecutive commands (rad); 0 = no limit",
            0.0,
            7.0,
            dynamic=True,
        ),
        Param(
            "quaternion_tolerance", 1e-3, "allowed | |q| - 1 | of the reference orientation", 1e-9, 0.1, dynamic=True
        ),
        Param("frame_id", "base_link", "frame the reference must be in ('' accepts any)", dynamic=True),
        Param("seed_joints", list(kin.VS6577.home), "configuration the first solution is chosen near (rad)"),
        ROBOT_MODEL,
    )

    def __init__(self) -> None:
        super().__init__()
        self.model = robot_model(self.cfg)
        seed = [float(v) for v in self.cfg["seed_joints"]]
        if len(seed) != 6 or not self.model.within_limits(seed):
            raise ParameterError(f"seed_joints must be 6 joint angles (rad) within the joint limits, got {seed}")
        self.q_prev = seed
        self.diag = Diagnostics(self, "ik")
        self.pub = self.create_publisher(JointState, JOINT_COMMAND, STREAM_QOS)
        # raw in and out: the pose is read and the command written straight as CDR bytes
        self.create_subscription(PoseStamped, REFERENCE_POSE, self._on_pose, STREAM_QOS, raw=True)
        self.writer = cdr.JointStateWriter(JOINT_NAMES)
        self.solved = 0

    def _on_pose(self, raw: bytes) -> None:
        try:
            t, frame, vals = cdr.pose_stamped_frame(raw)
        except cdr.CdrError as exc:
            self.diag.refuse("malformed", f"unreadable reference_pose: {exc}")
            return
        px, py, pz, ox, oy, oz, ow = vals
        if not finite(vals):
            self.diag.refuse("nan", f"pose at stamp {t // 1_000_000_000}.{t % 1_000_000_000:09d} has NaN/Inf")
            return
        want = self.cfg["frame_id"]
        if want and frame != want.encode():
            self.diag.refuse("frame", f"pose is in frame {frame.decode(errors='replace')!r}; expected {want!r}")
            return
        norm = math.sqrt(ox * ox + oy * oy + oz * oz + ow * ow)
        if abs(norm - 1.0) > self.cfg["quaternion_tolerance"]:
            self.diag.refuse(
                "quaternion", f"orientation |q| = {norm:.6g}; must be 1 +- {self.cfg['quaternion_tolerance']:g}"
            )
            return
        T = rows_of_pose((px, py, pz), (ox / norm, oy / norm, oz / norm, ow / norm))
        try:
            q = kin.solve_nearest(T, self.q_prev, model=self.model)
        except kin.NoSolutionError as exc:
            self.diag.refuse("unreachable", f"({px:.4f}, {py:.4f}, {pz:.4f}): {exc}")
            return
        ql = q.tolist()
        limit = self.cfg["max_step_rad"]
        if limit > 0.0:
            steps = [abs(a - b) for a, b in zip(ql, self.q_prev)]
            jump = max(steps)
            if jump > limit:
                j = steps.index(jump)
                self.diag.refuse(
                    "jump",
                    f"solution would move joint {j + 1} by {math.degrees(jump):.2f} deg > max_step_rad {limit:g} rad",
                )
                return
        self.q_prev = ql
        self.pub.publish(self.writer.pack(t, ql))
        self.solved += 1
        self.diag.values["solved"] = str(self.solved)


def main(argv: list[str] | None = None) -> int:
    return run_node(IkSolver, argv)


if __name__ == "__main__":
    sys.exit(main())
