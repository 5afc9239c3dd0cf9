"""Body model: kinematic tree, forward kinematics, default humanoid, motion import/export.

Convention: world ``W`` is right-handed and Z-up; axes and joint centres are given in ``W`` at
the zero pose (docs/design.md §2); angles in radians, lengths in metres. Y-up sources (URDF,
DeepMimic, BVH) are converted at the boundary by :mod:`vimocap.body.frames`.
"""

from vimocap.body.bvh import (
    BvhJoint,
    BvhMotion,
    bvh_forward_kinematics,
    bvh_local_rotations,
    bvh_to_poses,
    format_bvh,
    load_bvh,
    model_from_bvh,
    parse_bvh,
    poses_to_bvh,
    read_bvh,
    save_bvh,
    write_bvh,
)
from vimocap.body.deepmimic import (
    HUMANOID_LAYOUT,
    DeepMimicClip,
    DeepMimicLayout,
    clip_joint_rotations,
    clip_to_trajectory,
    load_deepmimic,
    parse_deepmimic,
    read_deepmimic,
)
from vimocap.body.fk import (
    chain_product,
    forward_kinematics,
    forward_kinematics_reference,
    joint_positions,
    joint_rotation,
    partial_products,
    site_positions,
)
from vimocap.body.frames import R_ZUP_YUP, rotation_yup_to_zup, rotation_zup_to_yup, yup_to_zup, zup_to_yup
from vimocap.body.humanoid import (
    DEFAULT_LIMITS_DEG,
    HumanoidConfig,
    default_humanoid,
    scale_model,
    scale_to_height,
    standing_height,
)
from vimocap.body.joint_angles import joint_angles, joint_angles_sequence, poses_from_joint_rotations
from vimocap.body.model import JOINT_TYPES, BodyModel, Capsule, Joint, JointInfo, Segment, Site
from vimocap.body.model_io import load_model, model_from_dict, model_from_toml, model_to_dict, model_to_toml, save_model
from vimocap.body.retarget import HUMAN_BVH_NAMES, retarget_bvh
from vimocap.body.trajectory import PoseTrajectory, loop_to_duration, resample

__all__ = [
    "BodyModel", "Capsule", "Joint", "JointInfo", "Segment", "Site", "JOINT_TYPES",
    "forward_kinematics", "forward_kinematics_reference", "joint_positions", "site_positions",
    "chain_product", "joint_rotation", "partial_products",
    "joint_angles", "joint_angles_sequence", "poses_from_joint_rotations",
    "HumanoidConfig", "DEFAULT_LIMITS_DEG", "default_humanoid", "scale_model", "scale_to_height", "standing_height",
    "R_ZUP_YUP", "yup_to_zup", "zup_to_yup", "rotation_yup_to_zup", "rotation_zup_to_yup",
    "load_model", "save_model", "model_to_dict", "model_from_dict", "model_to_toml", "model_from_toml",
    "PoseTrajectory", "resample", "loop_to_duration",
    "DeepMimicLayout", "HUMANOID_LAYOUT", "DeepMimicClip", "parse_deepmimic", "read_deepmimic",
    "clip_joint_rotations", "clip_to_trajectory", "load_deepmimic",
    "BvhJoint", "BvhMotion", "parse_bvh", "read_bvh", "format_bvh", "write_bvh", "bvh_local_rotations",
    "bvh_forward_kinematics", "poses_to_bvh", "bvh_to_poses", "model_from_bvh", "save_bvh", "load_bvh",
    "retarget_bvh", "HUMAN_BVH_NAMES",
]
