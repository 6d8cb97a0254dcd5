"""ament_python package vs6577: colcon installs the console scripts into lib/vs6577 (setup.cfg)."""

import os
import runpy
import sys
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup
from setuptools.command.develop import develop
from setuptools.command.install_scripts import install_scripts

PACKAGE = "vs6577"
# the node list and the CLI, from the one table (a plain-data module: nothing is imported with it)
TOPICS = runpy.run_path(str(Path(__file__).resolve().parent / "vs6577_common" / "topics.py"))
# On PATH (pip): vs6577 and vs6577-<node>, nothing generic. In lib/vs6577 (colcon, where only
# `ros2 run vs6577 <node>` looks): also the plain node names.
ROS_SCRIPT_DIR = ("lib", PACKAGE)
# every executable: the five nodes and the five in one process
EXECUTABLES = (*TOPICS["NODES"], TOPICS["ONE_PROCESS"][0])


def ros2_run_scripts(directory: str) -> list[str]:
    """Write lib/vs6577/<node> launchers when the scripts go there (setup.cfg, i.e. colcon)."""
    d = Path(directory)
    if d.parts[-2:] != ROS_SCRIPT_DIR:
        return []
    written = []
    for exe in EXECUTABLES:
        path = d / exe
        path.write_text(
            f"#!{sys.executable}\nimport sys\n\nfrom vs6577_eval.entry import run\n\nsys.exit(run({exe!r}))\n"
        )
        os.chmod(path, 0o755)
        written.append(str(path))
    return written


class InstallScripts(install_scripts):
    def run(self) -> None:
        super().run()
        self.outfiles += ros2_run_scripts(self.install_dir)


class Develop(develop):
    def install_wrapper_scripts(self, dist):
        result = super().install_wrapper_scripts(dist)
        ros2_run_scripts(self.script_dir)
        return result


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["vs6577_common*", "vs6577_kinematics*", "vs6577_driver*", "vs6577_eval*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (
            f"share/{PACKAGE}/config/paths",
            glob("config/paths/*.yaml") + glob("config/paths/*.txt"),
        ),  # a tum segment's poses
        (f"share/{PACKAGE}/config/moveit", glob("config/moveit/*")),
        (f"share/{PACKAGE}/urdf", glob("urdf/*.xacro")),
        (f"share/{PACKAGE}/rviz", glob("rviz/*.rviz")),
    ],
    package_data={
        "vs6577_common": ["py.typed"],
        "vs6577_kinematics": ["py.typed"],
        "vs6577_driver": ["py.typed"],
        "vs6577_eval": ["py.typed"],
    },
    # ROS (rclpy, messages) is deliberately absent: on a ROS install it comes
    # from apt; here requirements-ros.txt brings the PyPI wheels.
    # rosbags: the type store (message definitions, type hashes) and the reader, as tested
    install_requires=[
        "numpy>=1.26",
        "pyyaml>=6.0",
        "pyserial>=3.5",
        "rosbags>=0.11.9,<0.12",
        "matplotlib>=3.6",
        "scipy>=1.11",
    ],
    # `colcon test` runs the suite with pytest when pytest is a test dependency
    extras_require={"test": ["pytest", "hypothesis"]},
    python_requires=">=3.10",
    zip_safe=True,
    maintainer="vs6577 developers",
    maintainer_email="dev@vs6577.invalid",
    description="Denso VS-6577 kinematics, experiment, b-CAP driver and evaluator for ROS 2 Jazzy",
    license="Apache-2.0",
    cmdclass={"install_scripts": InstallScripts, "develop": Develop},
    entry_points={
        "console_scripts": [f"{TOPICS['CLI'][0]} = {TOPICS['CLI'][1]}:main"]
        + [f"vs6577-{exe.replace('_', '-')} = vs6577_eval.entry:main" for exe in EXECUTABLES],
    },
)
