"""Launch the five vs6577 nodes with config/experiment.yaml (on a real ROS 2 Jazzy install).

    ros2 launch vs6577 experiment.launch.py [profile:=paper] [report_dir:=/tmp/run]

The simulated driver starts enabled (start_enabled:=false keeps it disabled until
ros2 service call /driver/enable std_srvs/srv/Trigger); the trajectory starts by
itself once ik_solver and rmse_evaluator subscribed and the driver reports on
driver_status that it accepts commands, so a run never drives nothing. Stop with
Ctrl-C: the evaluator writes its report (marked interrupted before the end) and
closes the bag.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from launch import LaunchDescription
from vs6577_eval.topics import NODES


def generate_launch_description():
    config = os.path.join(get_package_share_directory("vs6577"), "config", "experiment.yaml")
    overrides = {
        "rmse_evaluator": {"report_dir": LaunchConfiguration("report_dir")},
        "driver": {"start_enabled": ParameterValue(LaunchConfiguration("start_enabled"), value_type=bool)},
        "trajectory_publisher": {"profile": LaunchConfiguration("profile")},
    }
    return LaunchDescription(
        [
            DeclareLaunchArgument("profile", default_value="short", description="short | paper | paper_sim"),
            DeclareLaunchArgument("report_dir", default_value=".", description="where the bag and the report go"),
            DeclareLaunchArgument(
                "start_enabled", default_value="true", description="enable the (simulated) driver at start"
            ),
        ]
        # every node of the package, sinks first (the one node list: vs6577_eval/topics.py)
        + [
            Node(package="vs6577", executable=exe, parameters=[config, overrides.get(exe, {})], output="screen")
            for exe in NODES
        ]
    )
