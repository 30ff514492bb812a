"""Visualisation: an offline rerun recording of every stage, and a PNG summary.

- ``Recording(path)``: a context manager writing a ``.rrd`` file (rerun
  application id ``edgs``; no viewer, no network); ``log_*`` methods for the
  observation, cloud, features, candidates, grasps, trajectory, simulated
  execution and text. Entity paths: see ``edgs_jax.viz.recording``.
  ``rerun PATH`` opens the file; ``recording_contents(path)`` reads it back.
- ``summary_png(path, observation, mask, features, action=..., ...)``: one
  image for people without the viewer (layout: ``edgs_jax.viz.summary``);
  ``plan_summary_png`` reads the arrays from a plan-like object.
- ``epsilon_colors``: the colour map used by both (red low -> green high,
  grey where not force closure).
"""

from edgs_jax.viz.geometry import Shapes, arm_shapes, epsilon_colors, flange_path, hand_shapes
from edgs_jax.viz.recording import Recording, cloud_colors, recording_contents
from edgs_jax.viz.summary import plan_summary_png, summary_image, summary_png

__all__ = [
    "Recording",
    "recording_contents",
    "cloud_colors",
    "summary_png",
    "summary_image",
    "plan_summary_png",
    "epsilon_colors",
    "Shapes",
    "hand_shapes",
    "arm_shapes",
    "flange_path",
]
