"""Denso VS-6577 kinematics: model, exact FK, analytic IK, Jacobian.

Pure Python + numpy; no ROS imports here, so the core runs and is tested
without a ROS install. The module-level functions use the VS-6577 model by
default and take ``model=`` for another OPW-class arm.
"""

from .fk import dh_chain, forward, forward_batch, forward_dh, wrist_centre
from .ik import BRANCH_NAMES, branches, inverse
from .ik_batch import inverse_batch
from .jacobian import Singularity, jacobian, manipulability, singularity
from .model import JOINT_NAMES, VS6577, DHRow, ModelError, RobotModel, load_model, model_from_dict
from .pose import (
    PoseError,
    check_transform,
    matrix_to_quaternion,
    matrix_to_rpy,
    pose_matrix,
    quaternion_to_matrix,
    quaternions_to_matrices,
    rotation_angle,
    rpy_to_matrix,
)
from .selection import NoSolutionError, solve_nearest, solve_path

__all__ = [
    "BRANCH_NAMES",
    "JOINT_NAMES",
    "VS6577",
    "DHRow",
    "ModelError",
    "NoSolutionError",
    "PoseError",
    "RobotModel",
    "Singularity",
    "branches",
    "check_transform",
    "dh_chain",
    "forward",
    "forward_batch",
    "forward_dh",
    "inverse",
    "inverse_batch",
    "jacobian",
    "load_model",
    "manipulability",
    "matrix_to_quaternion",
    "matrix_to_rpy",
    "model_from_dict",
    "pose_matrix",
    "quaternion_to_matrix",
    "quaternions_to_matrices",
    "rotation_angle",
    "rpy_to_matrix",
    "singularity",
    "solve_nearest",
    "solve_path",
    "wrist_centre",
]
