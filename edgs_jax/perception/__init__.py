"""Perception: RGB-D observations, point clouds, table plane, instance segmentation."""
