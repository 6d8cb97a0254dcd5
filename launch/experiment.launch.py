"""Launch the five vs6577 nodes (on a real ROS 2 Jazzy install), with the arm's description.

    ros2 launch vs6577 experiment.launch.py [profile:=paper] [report_dir:=/tmp/run]
    ros2 launch vs6577 experiment.launch.py path:=$(ros2 pkg prefix vs6577)/share/vs6577/config/paths/square.yaml
    ros2 launch vs6577 experiment.launch.py mode:=serial port:=socket://192.168.0.1:5007 \\
        start_enabled:=false namespace:=arm1 rviz:=true

Arguments (`ros2 launch vs6577 experiment.launch.py --show-args` lists them): mode, port, baud
(the driver: sim, or a controller over b-CAP), namespace (every node and topic but /diagnostics
and /tf), params_file (default: the installed config/experiment.yaml), use_sim_time,
start_enabled, rviz, profile, path, path_profile, report_dir, one_process (the five nodes in one process and
executor: the experiment_nodes executable). The simulated driver starts enabled by default; with
start_enabled:=false it waits for `ros2 service call <ns>/driver/enable std_srvs/srv/Trigger`,
and the trajectory starts only once the driver accepts commands. robot_state_publisher (with
the URDF of vs6577_kinematics.urdf) and RViz (rviz:=true, share/vs6577/rviz/vs6577.rviz) start
when those packages are installed. Stop with Ctrl-C: the evaluator writes its report (marked
interrupted before the end) and closes the bag.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from launch import LaunchDescription
from vs6577_common.topics import NODES, ONE_PROCESS
from vs6577_kinematics.share import installed

ARGUMENTS = (
    ("mode", "sim", "driver: sim (simulated servos) or serial (a controller over b-CAP on port)"),
    ("port", "/dev/ttyUSB0", "serial mode: device path or pyserial URL (socket://host:5007 = b-CAP over TCP)"),
    ("baud", "38400", "serial mode: baud rate"),
    ("namespace", "", "namespace of every node and topic (not /diagnostics, /tf)"),
    ("params_file", "", "parameter file for all nodes ('' = the installed config/experiment.yaml)"),
    ("use_sim_time", "false", "every node on /clock time"),
    ("start_enabled", "true", "enable the driver at start (false: call <ns>/driver/enable)"),
    ("rviz", "false", "open RViz with share/vs6577/rviz/vs6577.rviz"),
    ("profile", "short", "trajectory timing: short | paper | paper_sim"),
    ("path", "", "a path file (share/vs6577/config/paths/*.yaml) in place of the paper's experiment"),
    ("path_profile", "", "with path: one of the file's named profiles ('' = its own durations)"),
    ("report_dir", ".", "where the bag and the report go"),
    ("one_process", "false", "true: the five nodes in one process and executor (experiment_nodes), far less CPU"),
)


def generate_launch_description():
    share = get_package_share_directory("vs6577")
    arg = {name: LaunchConfiguration(name) for name, _, _ in ARGUMENTS}
    default_params = os.path.join(share, "config", "experiment.yaml")
    declared = [
        DeclareLaunchArgument(
            name, default_value=default_params if name == "params_file" else default, description=text
        )
        for name, default, text in ARGUMENTS
    ]
    sim_time = {"use_sim_time": ParameterValue(arg["use_sim_time"], value_type=bool)}
    overrides = {
        "rmse_evaluator": {"report_dir": arg["report_dir"]},
        "driver": {
            "mode": arg["mode"],
            "port": arg["port"],
            "baud": ParameterValue(arg["baud"], value_type=int),
            "start_enabled": ParameterValue(arg["start_enabled"], value_type=bool),
        },
        "trajectory_publisher": {
            "profile": arg["profile"],
            # as strings even when empty: an empty launch argument would not make a parameter of its own type
            "path": ParameterValue(arg["path"], value_type=str),
            "path_profile": ParameterValue(arg["path_profile"], value_type=str),
        },
    }
    # every node of the package, sinks first (the one node list: vs6577_common/topics.py)
    separate = UnlessCondition(arg["one_process"])
    nodes = [
        Node(
            package="vs6577",
            executable=exe,
            namespace=arg["namespace"],
            parameters=[arg["params_file"], overrides.get(exe, {}), sim_time],
            output="screen",
            condition=separate,
        )
        for exe in NODES
    ]
    # or the same five in one process: the parameter file is keyed by node name as before, and the
    # overrides, given to the whole process, are names that only their own node declares
    merged = {k: v for exe in NODES for k, v in overrides.get(exe, {}).items()}
    nodes.append(
        Node(
            package="vs6577",
            executable=ONE_PROCESS[0],
            namespace=arg["namespace"],
            parameters=[arg["params_file"], merged, sim_time],
            output="screen",
            condition=IfCondition(arg["one_process"]),
        )
    )
    if installed("robot_state_publisher"):
        from vs6577_kinematics.urdf import urdf

        description = {"robot_description": ParameterValue(urdf(), value_type=str)}
        nodes.append(
            Node(
                package="robot_state_publisher",
                executable="robot_state_publisher",
                namespace=arg["namespace"],
                parameters=[description, sim_time],
                output="screen",
            )
        )
    if installed("rviz2"):
        nodes.append(
            Node(
                package="rviz2",
                executable="rviz2",
                namespace=arg["namespace"],
                arguments=["-d", os.path.join(share, "rviz", "vs6577.rviz")],
                parameters=[sim_time],
                condition=IfCondition(arg["rviz"]),
            )
        )
    return LaunchDescription(declared + nodes)
