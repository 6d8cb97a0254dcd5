"""config/moveit/ against the URDF and the robot model: every link and joint it names exists, the
limits are the model's, the controller is the driver's action. (MoveIt itself needs a ROS install
and is not run here.)"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import yaml
from conftest import REPO

from vs6577_driver.nodes.driver import Driver
from vs6577_driver.nodes.follow_joint_trajectory import action_name
from vs6577_kinematics import urdf
from vs6577_kinematics.model import VS6577
from vs6577_kinematics.moveit_config import JOINT_LIMITS, joint_limits_text

MOVEIT = REPO / "config" / "moveit"


def _urdf():
    root = ET.fromstring(urdf.urdf())
    links = {e.get("name") for e in root.iter("link")}
    joints = {e.get("name"): e for e in root.iter("joint")}
    return links, joints


def test_the_srdf_names_only_links_and_joints_of_the_urdf():
    links, joints = _urdf()
    srdf = ET.parse(MOVEIT / "vs6577.srdf").getroot()
    chain = srdf.find("group[@name='vs6577_arm']/chain")
    assert chain is not None and chain.get("base_link") == "base_link" and chain.get("tip_link") == "tool0"
    named = {chain.get("base_link"), chain.get("tip_link")}
    named |= {e.get("name") for e in srdf.iter("link")}
    named |= {e.get(k) for e in srdf.iter("disable_collisions") for k in ("link1", "link2")}
    ee = srdf.find("end_effector")
    assert ee is not None and ee.get("parent_group") == "vs6577_arm"
    named |= {ee.get("parent_link"), srdf.find("virtual_joint").get("child_link")}
    assert named <= links, named - links
    home = {e.get("name"): float(e.get("value")) for e in srdf.find("group_state[@name='home']")}
    assert set(home) <= set(joints) and [home[n] for n in VS6577.joint_names] == list(VS6577.home)


def test_the_urdf_has_rep_199s_base_frame_at_base_link():
    links, joints = _urdf()
    assert {"base_link", "base", "flange", "tool0"} <= links
    j = joints["base_link-base"]
    assert j.get("type") == "fixed" and j.find("parent").get("link") == "base_link"
    assert [float(x) for x in j.find("origin").get("xyz").split()] == [0.0, 0.0, 0.0]


def test_joint_limits_are_the_models_and_the_file_is_generated_from_it():
    assert (REPO.joinpath(*JOINT_LIMITS)).read_text() == joint_limits_text(VS6577)
    limits = yaml.safe_load((MOVEIT / "joint_limits.yaml").read_text())["joint_limits"]
    _, joints = _urdf()
    for j, name in enumerate(VS6577.joint_names):
        lim = limits[name]
        assert lim["max_velocity"] == VS6577.velocity[j] and lim["max_acceleration"] == VS6577.acceleration[j]
        assert (lim["min_position"], lim["max_position"]) == (VS6577.lower[j], VS6577.upper[j])
        u = joints[name].find("limit")
        assert float(u.get("velocity")) == VS6577.velocity[j]
        assert (float(u.get("lower")), float(u.get("upper"))) == (VS6577.lower[j], VS6577.upper[j])


def test_kinematics_and_controllers_point_at_the_group_and_the_drivers_action():
    kin = yaml.safe_load((MOVEIT / "kinematics.yaml").read_text())
    assert set(kin) == {"vs6577_arm"}
    ctl = yaml.safe_load((MOVEIT / "moveit_controllers.yaml").read_text())
    mgr = ctl["moveit_simple_controller_manager"]
    (name,) = mgr["controller_names"]
    c = mgr[name]
    assert c["type"] == "FollowJointTrajectory" and c["joints"] == list(VS6577.joint_names)
    default = next(p.default for p in Driver.PARAMS if p.name == "controller_name")
    assert f"{name}/{c['action_ns']}" == action_name(default)
