"""The package's ROS interface as data, each fact once: topics with their message types, the nodes.

Nodes create their publishers and subscriptions with these names (relative, so a namespace or
remap moves them), the bag writer and reader take the types from here, and setup.py, the launch
file, the experiment runner and the tests take the node list from here. Pure data: no imports,
so setup.py can read it before anything is installed.
"""

REFERENCE_POSE = "reference_pose"
TRAJECTORY_PHASE = "trajectory_phase"
TRAJECTORY_WINDOWS = "trajectory_windows"
JOINT_COMMAND = "joint_command"
JOINT_STATES = "joint_states"
DRIVER_STATUS = "driver_status"
FK_POSE = "fk_pose"
TRACKING_ERROR = "tracking_error"
DIAGNOSTICS = "diagnostics"

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"

# topic -> message type, for every topic of the experiment (DESIGN section 4)
TOPIC_TYPES = {
    REFERENCE_POSE: POSE_STAMPED,
    FK_POSE: POSE_STAMPED,
    JOINT_COMMAND: JOINT_STATE,
    JOINT_STATES: JOINT_STATE,
    TRAJECTORY_PHASE: STRING,
    TRAJECTORY_WINDOWS: STRING,
    TRACKING_ERROR: "geometry_msgs/msg/Vector3Stamped",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
    DRIVER_STATUS: STRING,
}

# the four 1024 Hz streams, in pipeline order
STREAMS = (REFERENCE_POSE, JOINT_COMMAND, JOINT_STATES, FK_POSE)

# what analysis reads (its --ROLE-topic options), and the topic each role is on by default
ROLES = {"reference": REFERENCE_POSE, "output": FK_POSE, "command": JOINT_COMMAND, "joints": JOINT_STATES}

# executable -> module with main(), in the order the experiment starts them (sinks first)
NODES = {
    "rmse_evaluator": "vs6577_eval.nodes.evaluator",
    "fk_publisher": "vs6577_kinematics.nodes.fk_publisher",
    "driver": "vs6577_driver.nodes.driver",
    "ik_solver": "vs6577_kinematics.nodes.ik_solver",
    "trajectory_publisher": "vs6577_kinematics.nodes.trajectory_publisher",
}
# the user CLI beside the nodes
CLI = ("vs6577", "vs6577_eval.cli")
