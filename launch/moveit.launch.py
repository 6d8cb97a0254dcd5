"""MoveIt 2 on the VS-6577 (on a ROS 2 Jazzy install with MoveIt): the driver, robot_state_publisher
and move_group with config/moveit/.

    ros2 launch vs6577 moveit.launch.py                       # the simulated arm
    ros2 launch vs6577 moveit.launch.py mode:=serial port:=socket://192.168.0.1:5007

move_group starts only where moveit_ros_move_group is installed (otherwise the launch says so and
runs the driver alone); it executes plans on the driver's
/vs6577_arm_controller/follow_joint_trajectory (config/moveit/moveit_controllers.yaml). Not run
in this package's tests: they have no ROS install.
"""

import os

import yaml
from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, LogInfo
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from launch import LaunchDescription
from vs6577_kinematics import urdf
from vs6577_kinematics.share import installed

ARGUMENTS = (
    ("mode", "sim", "driver: sim (simulated servos) or serial (a controller over b-CAP on port)"),
    ("port", "/dev/ttyUSB0", "serial mode: device path or pyserial URL (socket://host:5007 = b-CAP over TCP)"),
    ("start_enabled", "true", "enable the driver at start (false: call /driver/enable)"),
)


def _yaml(share: str, name: str) -> dict:
    with open(os.path.join(share, "config", "moveit", name)) as f:
        return yaml.safe_load(f)


def generate_launch_description():
    share = get_package_share_directory("vs6577")
    arg = {name: LaunchConfiguration(name) for name, _, _ in ARGUMENTS}
    # as strings: a URDF or SRDF is no YAML value
    description = {"robot_description": ParameterValue(urdf.urdf(), value_type=str)}
    with open(os.path.join(share, "config", "moveit", "vs6577.srdf")) as f:
        semantic = {"robot_description_semantic": ParameterValue(f.read(), value_type=str)}
    actions = [DeclareLaunchArgument(n, default_value=d, description=t) for n, d, t in ARGUMENTS]
    actions.append(
        Node(
            package="vs6577",
            executable="driver",
            name="driver",
            parameters=[{"mode": arg["mode"], "port": arg["port"], "start_enabled": arg["start_enabled"]}],
            output="screen",
        )
    )
    if installed("robot_state_publisher"):
        actions.append(Node(package="robot_state_publisher", executable="robot_state_publisher",
                            parameters=[description]))  # fmt: skip
    if not installed("moveit_ros_move_group"):
        actions.append(LogInfo(msg="moveit_ros_move_group is not installed: the driver runs without move_group"))
        return LaunchDescription(actions)
    actions.append(
        Node(
            package="moveit_ros_move_group",
            executable="move_group",
            output="screen",
            parameters=[
                description,
                semantic,
                {"robot_description_kinematics": _yaml(share, "kinematics.yaml")},
                {"robot_description_planning": _yaml(share, "joint_limits.yaml")},
                _yaml(share, "moveit_controllers.yaml"),
                {"planning_pipelines": ["ompl"], "publish_robot_description_semantic": True},
            ],
        )
    )
    return LaunchDescription(actions)
