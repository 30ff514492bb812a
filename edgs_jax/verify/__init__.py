"""Verification: DexGraspBench's simulated grasp-success protocol on MuJoCo C and MJX.

``verify_candidates(actions, obj, object_pose, mu=None, backend="auto")``
runs the protocol (``protocol.py``: pre-grasp -> grasp -> squeeze, then a
pull of 10 m/s^2 times the object's mass along world +-x, +-y, +-z for 2 s
each; success = the object moves < 5 cm and turns < 15 degrees in every
direction; penetration > 1 cm at the grasp fails) and returns a
``VerifyResult``. ``close_on_object`` is a MuJoCo reference finger closure
used to build known grasps.
"""

from edgs_jax.verify.api import BACKENDS, VerifyResult, default_backend, verify_candidates
from edgs_jax.verify.closing import close_on_object, finger_contacts
from edgs_jax.verify.model import VerifyModel, build_verify_model, hand_poses_in_object
from edgs_jax.verify.protocol import DIRECTION_NAMES, DIRECTIONS, FailureCause, ProtocolSettings, hand_schedule

__all__ = [
    "BACKENDS",
    "DIRECTIONS",
    "DIRECTION_NAMES",
    "FailureCause",
    "ProtocolSettings",
    "VerifyModel",
    "VerifyResult",
    "build_verify_model",
    "close_on_object",
    "default_backend",
    "finger_contacts",
    "hand_poses_in_object",
    "hand_schedule",
    "verify_candidates",
]
