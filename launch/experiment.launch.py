"""Launch the five vs6577 nodes with config/experiment.yaml (on a real ROS 2 Jazzy install).

    ros2 launch vs6577 experiment.launch.py [profile:=paper] [report_dir:=/tmp/run]

The trajectory starts by itself once ik_solver and rmse_evaluator subscribed;
enable the driver first: ros2 service call /driver/enable std_srvs/srv/Trigger
(or pass start_enabled:=true). Stop with Ctrl-C: the evaluator writes its report
and closes the bag.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from launch import LaunchDescription


def generate_launch_description():
    config = os.path.join(get_package_share_directory("vs6577"), "config", "experiment.yaml")
    profile = LaunchConfiguration("profile")
    report_dir = LaunchConfiguration("report_dir")
    start_enabled = LaunchConfiguration("start_enabled")
    return LaunchDescription(
        [
            DeclareLaunchArgument("profile", default_value="short", description="short | paper | paper_sim"),
            DeclareLaunchArgument("report_dir", default_value=".", description="where the bag and the report go"),
            DeclareLaunchArgument("start_enabled", default_value="false", description="enable the driver at start"),
            Node(package="vs6577", executable="rmse_evaluator", parameters=[config, {"report_dir": report_dir}], output="screen"),
            Node(package="vs6577", executable="fk_publisher", parameters=[config], output="screen"),
            Node(package="vs6577", executable="driver", parameters=[config, {"start_enabled": ParameterValue(start_enabled, value_type=bool)}], output="screen"),
            Node(package="vs6577", executable="ik_solver", parameters=[config], output="screen"),
            Node(package="vs6577", executable="trajectory_publisher", parameters=[config, {"profile": profile}], output="screen"),
        ]
    )
