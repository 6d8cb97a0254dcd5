"""ament_python package vs6577: colcon installs the console scripts into lib/vs6577 (setup.cfg)."""

import runpy
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "vs6577"
# the node list and the CLI, from the one table (a plain-data module: nothing is imported with it)
TOPICS = runpy.run_path(str(Path(__file__).resolve().parent / "vs6577_eval" / "topics.py"))

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["vs6577_kinematics*", "vs6577_driver*", "vs6577_eval*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/urdf", glob("urdf/*.xacro")),
        (f"share/{PACKAGE}/rviz", glob("rviz/*.rviz")),
    ],
    package_data={"vs6577_kinematics": ["py.typed"], "vs6577_driver": ["py.typed"], "vs6577_eval": ["py.typed"]},
    # ROS (rclpy, messages) is deliberately absent: on a ROS install it comes
    # from apt; here requirements-ros.txt brings the PyPI wheels.
    install_requires=["numpy>=1.26", "pyyaml>=6.0", "pyserial>=3.5", "rosbags>=0.10", "matplotlib>=3.6"],
    python_requires=">=3.10",
    zip_safe=True,
    maintainer="vs6577 developers",
    maintainer_email="dev@vs6577.invalid",
    description="Denso VS-6577 kinematics, experiment, b-CAP driver and evaluator for ROS 2 Jazzy",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [f"{TOPICS['CLI'][0]} = {TOPICS['CLI'][1]}:main"]
        + [f"{exe} = {module}:main" for exe, module in TOPICS["NODES"].items()],
    },
)
