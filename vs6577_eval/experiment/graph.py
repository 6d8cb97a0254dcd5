"""What the experiment waits for before its trajectory starts: the ROS graph and each stream's
writers and readers matched, as the nodes themselves report it."""

from __future__ import annotations

from vs6577_common.topics import FK_POSE, JOINT_COMMAND, JOINT_STATES, REFERENCE_POSE

# topic -> subscribers that must be in the graph before the trajectory starts
REQUIRED = {REFERENCE_POSE: 2, JOINT_COMMAND: 2, JOINT_STATES: 2, FK_POSE: 1}
# node -> ("pub" | "sub", topic, peers it must have matched itself): each writer has matched each
# reader of its stream and each reader its writer, as the nodes see it (their ~/matched service)
MATCHED = {
    "trajectory_publisher": (("pub", REFERENCE_POSE, 2),),
    "ik_solver": (("sub", REFERENCE_POSE, 1), ("pub", JOINT_COMMAND, 2)),
    "driver": (("sub", JOINT_COMMAND, 1), ("pub", JOINT_STATES, 2)),
    "fk_publisher": (("sub", JOINT_STATES, 1), ("pub", FK_POSE, 1)),
    "rmse_evaluator": tuple(("sub", t, 1) for t in (REFERENCE_POSE, JOINT_COMMAND, JOINT_STATES, FK_POSE)),
}
