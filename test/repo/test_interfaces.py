"""The control_msgs the action tests use has Jazzy's definitions: the same type hashes (a
distribution's, or the one test/interfaces/build makes)."""

from __future__ import annotations

import json
from pathlib import Path

from ament_index_python.packages import get_package_share_directory

JAZZY = {
    "action/FollowJointTrajectory": "RIHS01_738ebcb7a2d7cfa42f9f1001cc99ce3a4383d1cfe508015d9be8485e4b1c66f6",
}


def test_follow_joint_trajectory_has_jazzys_type_hash():
    share = Path(get_package_share_directory("control_msgs"))
    for name, want in JAZZY.items():
        desc = json.loads((share / f"{name}.json").read_text())
        hashes = desc["type_hashes"]
        got = next(h["hash_string"] for h in hashes if h["type_name"] == f"control_msgs/{name}")
        assert got == want, (name, got)
