"""edgs_kernels: pure JAX kernels of edgs-jax (arrays in, arrays out).

Installed from the repository's ``kernels/`` folder under the unique import
name ``edgs_kernels``; ``from edgs_jax import kernels`` gives the same module.
This package never imports ``edgs_jax``.

Rules every kernel follows:
- One item per call (one configuration, one grasp, one pose); batch with
  ``jax.vmap``. Functions that take a leading batch axis say so.
- Structure is static and typed as NumPy/int (parent indices, joint types,
  contact budgets); values are ``jax.Array`` and traced (angles, poses, mu).
- No ``jax.jit`` inside kernels: callers jit at their entry points.
- Units: metres, radians, kilograms, seconds; quaternions w-x-y-z.
"""

from edgs_kernels import rotations
from edgs_kernels.hand import hand_ctrl, hand_h_from_native, hand_h_from_qpos, hand_native_command, hand_qpos
from edgs_kernels.kinematic_tree import GeomType, JointType, KinematicTree
from edgs_kernels.kinematics import (
    Kinematics,
    forward_kinematics,
    forward_kinematics_batch,
    geom_frames,
    frames,
    site_frames,
    site_positions,
)
from edgs_kernels.rotations import (
    axis_angle_to_quat,
    mat_to_quat,
    mat_to_rotvec,
    pose_to_mat,
    quat_conj,
    quat_mul,
    quat_normalize,
    quat_rotate,
    quat_to_mat,
    quat_to_rotvec,
    rotvec_to_mat,
    rotvec_to_quat,
    transform_points,
)
from edgs_kernels.arm_collision import ArmCapsules, arm_clearance, ur5_capsules
from edgs_kernels.stomp import (
    StompConfig,
    StompCosts,
    StompResult,
    StompScene,
    StompWeights,
    motion_cost,
    stomp_plan,
    stomp_plan_goals,
    straight_line,
    trajectory_costs,
)
from edgs_kernels.candidates import Candidate, affordance, evaluate_batch, evaluate_candidate
from edgs_kernels.sampling import flip_pinch, grasp_frame, sample_wrist_poses
from edgs_kernels.ur5 import UR5_DH, UR5_Q_LOWER, UR5_Q_UPPER, UR5E_DH, URDH, ur5_fk, ur5_fk_frames, ur5_ik, ur5_ik_nearest
# ``sdf`` is the query function (the issue's ``kernels.sdf(field, points)``); import the
# module's other names with ``from edgs_kernels.sdf import ...``.
from edgs_kernels.sdf import SDFField, point_triangle_distance_sq, sdf, sdf_and_normal, sdf_normal
from edgs_kernels.hand_points import HandPoints, hand_points, points_in_hand
from edgs_kernels.closing import (Closing, PlacedField, Touch, approach_until_contact, close_hand, contacts_at,
                                  placed_field, raise_above_table)
from edgs_kernels.intersection import Intersection, ThumbCurve, intersection_features, thumb_contact_curve
from edgs_kernels.wrench import contact_wrenches, friction_cone, torque_scale, wrenches_per_contact
from edgs_kernels.quality import (
    enclosing_radius,
    epsilon,
    epsilon_surrogate,
    force_closure,
    grasp_quality,
    soft_epsilon,
)
from edgs_kernels.refine import Clutter, Energy, Refined, RefineWeights, grasp_energy, refine_grasps

__all__ = [
    "Candidate",
    "affordance",
    "evaluate_batch",
    "evaluate_candidate",
    "flip_pinch",
    "grasp_frame",
    "sample_wrist_poses",
    "rotations",
    "KinematicTree",
    "JointType",
    "GeomType",
    "Kinematics",
    "forward_kinematics",
    "forward_kinematics_batch",
    "frames",
    "geom_frames",
    "site_frames",
    "site_positions",
    "hand_ctrl",
    "hand_qpos",
    "hand_h_from_qpos",
    "hand_native_command",
    "hand_h_from_native",
    "axis_angle_to_quat",
    "mat_to_quat",
    "mat_to_rotvec",
    "pose_to_mat",
    "quat_conj",
    "quat_mul",
    "quat_normalize",
    "quat_rotate",
    "quat_to_mat",
    "quat_to_rotvec",
    "rotvec_to_mat",
    "rotvec_to_quat",
    "transform_points",
    "URDH",
    "UR5_DH",
    "UR5E_DH",
    "UR5_Q_LOWER",
    "UR5_Q_UPPER",
    "ur5_fk",
    "ur5_fk_frames",
    "ur5_ik",
    "ur5_ik_nearest",
    "SDFField",
    "sdf",
    "sdf_normal",
    "sdf_and_normal",
    "point_triangle_distance_sq",
    "ArmCapsules",
    "ur5_capsules",
    "arm_clearance",
    "StompConfig",
    "StompWeights",
    "StompScene",
    "StompCosts",
    "StompResult",
    "stomp_plan",
    "stomp_plan_goals",
    "trajectory_costs",
    "straight_line",
    "motion_cost",
    "HandPoints",
    "hand_points",
    "points_in_hand",
    "PlacedField",
    "placed_field",
    "Closing",
    "approach_until_contact",
    "raise_above_table",
    "close_hand",
    "Touch",
    "contacts_at",
    "Intersection",
    "intersection_features",
    "ThumbCurve",
    "thumb_contact_curve",
    "friction_cone",
    "contact_wrenches",
    "torque_scale",
    "wrenches_per_contact",
    "epsilon",
    "force_closure",
    "grasp_quality",
    "epsilon_surrogate",
    "soft_epsilon",
    "enclosing_radius",
    "Clutter",
    "Energy",
    "Refined",
    "RefineWeights",
    "grasp_energy",
    "refine_grasps",
]
