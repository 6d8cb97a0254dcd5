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
# trajectory_msgs/JointTrajectory into the driver (planners, rqt_joint_trajectory_controller)
JOINT_TRAJECTORY = "joint_trajectory"
JOINT_STATES = "joint_states"
DRIVER_STATUS = "driver_status"
# the driver's robot status for clients (vs6577_common/robot_status.py), latched
ROBOT_STATUS = "robot_status"
# std_msgs/Float64 into the driver, private: the speed scaling factor (as joint_trajectory_controller's)
SPEED_SCALING_INPUT = "~/speed_scaling_input"
# the action, under the driver's controller_name (control_msgs/action/FollowJointTrajectory)
FOLLOW_JOINT_TRAJECTORY = "follow_joint_trajectory"
FK_POSE = "fk_pose"
TRACKING_ERROR = "tracking_error"
# absolute, as diagnostic_aggregator and rqt_robot_monitor expect: every node reports on /diagnostics,
# namespaced or not (its status names carry the namespace)
DIAGNOSTICS = "/diagnostics"
# written into the bag by the evaluator (not subscribed): the arm's description and its frames,
# so a bag replay shows the arm in RViz or Foxglove; absolute, as robot_state_publisher has them
ROBOT_DESCRIPTION = "/robot_description"
TF = "/tf"
TF_STATIC = "/tf_static"

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"

# topic -> message type, for every topic of the experiment (DESIGN section 4)
TOPIC_TYPES = {
    REFERENCE_POSE: POSE_STAMPED,
    FK_POSE: POSE_STAMPED,
    JOINT_COMMAND: JOINT_STATE,
    JOINT_STATES: JOINT_STATE,
    JOINT_TRAJECTORY: "trajectory_msgs/msg/JointTrajectory",
    TRAJECTORY_PHASE: STRING,
    TRAJECTORY_WINDOWS: STRING,
    TRACKING_ERROR: "geometry_msgs/msg/Vector3Stamped",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
    DRIVER_STATUS: STRING,
    ROBOT_STATUS: STRING,
    ROBOT_DESCRIPTION: STRING,
    TF: "tf2_msgs/msg/TFMessage",
    TF_STATIC: "tf2_msgs/msg/TFMessage",
}

# QoS classes as (reliability, durability, keep-last depth); the nodes build their profiles from
# these and the bag records each topic's as its offered profile, so `ros2 bag play` offers a
# latched topic transient-local again.
#   stream: two seconds of a 1024 Hz stream may queue while a subscriber is busy
#   latched: a late subscriber still gets the current phase, windows, description
#   status: latched and deep enough that the evaluator records every driver status while busy
QOS_CLASSES = {
    "stream": ("reliable", "volatile", 2048),
    "latched": ("reliable", "transient_local", 1),
    "status": ("reliable", "transient_local", 100),
    "diagnostics": ("reliable", "volatile", 10),
    "tf": ("reliable", "volatile", 100),
    "trajectory": ("reliable", "volatile", 10),
}
TOPIC_QOS = {
    REFERENCE_POSE: "stream",
    FK_POSE: "stream",
    JOINT_COMMAND: "stream",
    JOINT_STATES: "stream",
    TRACKING_ERROR: "stream",
    TRAJECTORY_PHASE: "latched",
    TRAJECTORY_WINDOWS: "latched",
    DRIVER_STATUS: "status",
    ROBOT_STATUS: "latched",
    DIAGNOSTICS: "diagnostics",
    JOINT_TRAJECTORY: "trajectory",
    ROBOT_DESCRIPTION: "latched",
    TF: "tf",
    TF_STATIC: "latched",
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
    "trajectory_publisher": "vs6577_eval.nodes.trajectory_publisher",
}
# the five nodes in one process and executor (`vs6577 experiment --one-process`, launch one_process:=true)
ONE_PROCESS = ("experiment_nodes", "vs6577_eval.nodes.together")
# the user CLI beside the nodes
CLI = ("vs6577", "vs6577_eval.cli")
