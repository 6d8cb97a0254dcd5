"""fk_publisher: joint_states -> fk_pose, the TCP pose of the measured joints.

Topics
  joint_states  sensor_msgs/JointState      (in) joint_1..joint_6 in any order, rad
  fk_pose       geometry_msgs/PoseStamped   (out) base_link, the joint state's own stamp
  diagnostics   diagnostic_msgs/DiagnosticArray  refusals (missing/unknown joints, NaN)
"""

from __future__ import annotations

import sys

import numpy as np
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from vs6577_common import cdr
from vs6577_common.nodes.base import VsNode
from vs6577_common.nodes.diagnostics import Diagnostics
from vs6577_common.nodes.qos import STREAM_QOS
from vs6577_common.nodes.runtime import run_node
from vs6577_common.params import Param
from vs6577_common.topics import FK_POSE, JOINT_STATES
from vs6577_kinematics.fk import forward_flat
from vs6577_kinematics.nodes.arm import ROBOT_MODEL, JointStream, robot_model
from vs6577_kinematics.pose import quaternion_of_flat


class FkPublisher(VsNode):
    NAME = "fk_publisher"
    PARAMS = (Param("frame_id", "base_link", "frame_id of the published poses", dynamic=True), ROBOT_MODEL)

    def __init__(self) -> None:
        super().__init__()
        self.model = robot_model(self.cfg)
        self.diag = Diagnostics(self, "fk")
        self.pub = self.create_publisher(PoseStamped, FK_POSE, STREAM_QOS)
        # raw in and out: joints read and the pose written straight as CDR bytes
        self.create_subscription(JointState, JOINT_STATES, self._on_joints, STREAM_QOS, raw=True)
        self.read = JointStream()
        self.writer = cdr.PoseStampedWriter(self.cfg["frame_id"])

    def on_parameter(self, name: str, value: object) -> None:
        if name == "frame_id":
            self.writer = cdr.PoseStampedWriter(str(value))

    def _on_joints(self, raw: bytes) -> None:
        try:
            t, q, why = self.read(raw)
        except cdr.CdrError as exc:
            q, why = None, f"unreadable joint_states: {exc}"
        if q is None:
            self.diag.refuse("joints", why)
            return
        m = forward_flat(q, self.model)
        if self.model.has_tool:
            m = (np.array(m).reshape(4, 4) @ self.model.tool).ravel().tolist()
        self.pub.publish(self.writer.pack(t, (m[3], m[7], m[11], *quaternion_of_flat(m))))


def main(argv: list[str] | None = None) -> int:
    return run_node(FkPublisher, argv)


if __name__ == "__main__":
    sys.exit(main())
