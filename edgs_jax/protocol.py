"""Facts the planner, the simulation and the verifiers share: the grasp's hand schedule, the lift, the UR5's mount.

Nothing heavy loads with it (NumPy only inside its functions), so the
planner and the command line's parser import it without the simulator. Units: metres, seconds; h in [0, 1] (0 open, 1
closed) in the order little, ring, middle, index, thumb bend, thumb
rotation; quaternions w-x-y-z.

- ``ACTION_DIM``: a 12-D action is [wrist position (3), rotation vector (3), h (6)].
- ``PREGRASP_MARGIN``: h units the bending DOFs open before the approach (the
  pre-shape ``shift_bend(h, -PREGRASP_MARGIN)``; 1 would be fully open).
- ``SQUEEZE``: h units the bending DOFs close past h once it is reached.
- ``LIFT_HEIGHT``: m the wrist rises after closing (execution, the lift twin, the
  planner's lift check). ``HOLD_TIME``: s the lifted grasp is held before it is judged.
- ``TRANSFER_DISTANCE``: m the lifted object is carried horizontally to the place pose
  (the paper's transfer), ``CARRY_RISE`` m higher than the lift.
- ``LIFT_FRACTION`` / ``TRANSFER_FRACTION``: the shares of the lift and of the transfer the
  target must follow for a success (the world's judge and the perceived twin's verdict).
- ``UR5_BASE_POSE``: (pos, quat) of the UR5 base (DH frame 0) in the table scene's
  world; ``default_base_pose()`` as a (4, 4). ``HOME_Q``: (6,) the simulated arm's
  start joints (the flange beside the table, out of the camera's view).
- ``Progress``: the callback long steps report through; ``VERIFY_PROTOCOLS``: the
  simulations a request's candidates can be checked with (``pipeline.sim_verifier``).
"""

from __future__ import annotations

import sys
from collections.abc import Callable

ACTION_DIM = 12
BEND_DOFS = (0, 1, 2, 3, 4)  # little, ring, middle, index, thumb bend (thumb rotation = 5)
PREGRASP_MARGIN = 0.3
SQUEEZE = 0.3
LIFT_HEIGHT = 0.10
HOLD_TIME = 2.0
TRANSFER_DISTANCE = 0.30
CARRY_RISE = 0.10
LIFT_FRACTION = 0.8  # the target must rise this share of the lift
TRANSFER_FRACTION = 0.8  # and travel this share of the transfer, horizontally
UR5_BASE_POSE = ((-0.45, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))  # world (-0.45, 0, 0), base x along world +x
# Flange at base (0.0, -0.40, 0.50), fingers down: beside the table, out of the overhead camera's view.
HOME_Q = (4.989, -2.887, 1.142, 0.175, -1.571, 0.276)

Progress = Callable[[str, str], None]  # progress(stage, text): what a long step is doing now
# The simulations a request can check the planner's ranked candidates with (``pipeline.sim_verifier``).
VERIFY_PROTOCOLS = ("pull", "lift", "path")
VERIFY_HELP = ("the planner verifies its ranked candidates in simulation before taking the top 3: pull (the "
               "default: the hand held in space, six pulls on the object), lift (a copy of the scene: approach, "
               "close, lift, hold) or path (lift, then the top 3's whole planned motions in that copy, "
               "transfer included: the first that holds is chosen)")


def default_base_pose():
    """T_world_base (4, 4) float64 of the UR5 in the default table scene (``UR5_BASE_POSE``)."""
    from edgs_jax.transforms import pose_matrix

    return pose_matrix(*UR5_BASE_POSE)


def shift_bend(h, delta: float):
    """h (..., 6) with its five bending DOFs moved by ``delta``, clipped to [0, 1], the thumb rotation
    kept: the pre-shapes (``delta`` < 0) and squeezes of verification, execution and the planner's
    approach check. A JAX array (traced too) gives a JAX array; anything else a new float64 array."""
    import numpy as np

    bend = np.asarray(BEND_DOFS)
    jax = sys.modules.get("jax")  # a JAX array exists only once jax is loaded: no import here
    if jax is not None and isinstance(h, jax.Array):
        return h.at[..., bend].set((h[..., bend] + delta).clip(0.0, 1.0))
    out = np.array(h, dtype=np.float64)
    out[..., bend] = np.clip(out[..., bend] + delta, 0.0, 1.0)
    return out
