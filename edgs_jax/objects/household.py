"""Household items of the paper's application scenarios, from convex parts.

The cracker box's size is YCB 003's nominal 60 x 158 x 210 (cross-checked in
the hardware facts); every other size and mass is an estimate of a typical
item, marked "estimate" in ``source``. Build frame: millimetres, z up,
bottom at 0; the toothpaste tube and the remote lie along x.
"""

from __future__ import annotations

import numpy as np

from edgs_jax.objects import primitives as pr
from edgs_jax.objects.model import register

_CAT = "household"


@register("bowl", category=_CAT, material="ceramic", mass=0.300, color_name="white", shape="bowl",
          synonyms=("bowl", "dish", "cereal bowl", "soup bowl", "salad bowl"),
          description="a bowl to eat soup or cereal from",
          target_extents=(150.0, 150.0, 60.0), source="estimate: a 150 x 60 ceramic bowl, 4 mm wall, 300 g")
def _bowl():
    return [pr.cylinder(45.0, 0.0, 6.0, segments=32)] + pr.tube(42.0, 46.0, 6.0, 60.0, 71.0, 75.0, segments=16,
                                                                 arc_points=3)


@register("sponge", category=_CAT, material="foam", mass=0.010, color_name="yellow", shape="box",
          synonyms=("sponge", "scrubber", "dish sponge", "scouring pad"),
          description="a sponge to wash the dishes with",
          target_extents=(95.0, 65.0, 30.0), source="estimate: a 95 x 65 x 30 kitchen sponge, 10 g")
def _sponge():
    return [pr.box((95.0, 65.0, 30.0), (0.0, 0.0, 15.0))]


@register("glass", category=_CAT, material="glass", mass=0.250, color_name="clear", shape="cylinder",
          synonyms=("glass", "drinking glass", "tumbler", "water glass", "cup"),
          description="a glass to drink water from",
          target_extents=(70.0, 70.0, 120.0), source="estimate: a 70 x 120 tumbler, 3 mm wall, 8 mm base, 250 g")
def _glass():
    return [pr.cylinder(31.0, 0.0, 8.0, segments=32)] + pr.tube(28.0, 31.0, 8.0, 120.0, 32.0, 35.0, segments=16,
                                                                 arc_points=3)


@register("water_bottle", category=_CAT, material="plastic", mass=0.520, color_name="blue", shape="bottle",
          synonyms=("bottle", "water bottle", "plastic bottle", "water", "drink"),
          description="a bottle of water to drink",
          target_extents=(65.0, 65.0, 220.0), source="estimate: a full 500 ml PET bottle, 65 x 220, 520 g")
def _water_bottle():
    return [
        pr.cylinder(32.5, 0.0, 160.0, segments=24),
        pr.loft([(pr.circle(32.5, 24), 160.0), (pr.circle(14.0, 12), 195.0)]),
        pr.cylinder(13.5, 194.0, 205.0, segments=12),
        pr.cylinder(15.0, 204.0, 220.0, segments=16),
    ]


@register("cracker_box", category=_CAT, material="cardboard", mass=0.411, color_name="red", shape="box",
          synonyms=("box", "cracker box", "crackers", "cereal box", "cheez-it", "carton", "snack box"),
          description="a box of crackers to snack on",
          target_extents=(158.0, 60.0, 210.0),
          source="YCB 003_cracker_box nominal 60 x 158 x 210 (cross-checked); 411 g is the YCB figure as "
                 "recalled, not confirmed in the facts")
def _cracker_box():
    return [pr.box((158.0, 60.0, 210.0), (0.0, 0.0, 105.0))]


@register("toothpaste", category=_CAT, material="plastic", mass=0.120, color_name="white", shape="tube",
          synonyms=("toothpaste", "toothpaste tube", "tube", "paste"),
          description="toothpaste to brush your teeth with",
          target_extents=(168.0, 50.0, 28.0), source="estimate: a 100 ml tube lying flat, 168 x 50 x 28, 120 g")
def _toothpaste():
    ring = pr.circle(1.0, 16) * np.array([18.0, 14.0])  # (y, z) semi-axes at the shoulder
    shoulder = np.column_stack([np.zeros(16), ring[:, 0], ring[:, 1] + 14.0])
    crimp = np.array([[150.0, y, z] for y in (-25.0, 25.0) for z in (12.5, 15.5)])
    cap_ring = pr.circle(12.0, 12)
    cap = np.concatenate([np.column_stack([np.full(12, x), cap_ring[:, 0], cap_ring[:, 1] + 14.0])
                          for x in (-18.0, 1.0)])
    return [pr.hull(np.concatenate([shoulder, crimp])), pr.hull(cap)]


@register("remote", category=_CAT, material="plastic", mass=0.120, color_name="black", shape="box",
          synonyms=("remote", "remote control", "tv remote", "controller", "clicker"),
          description="a remote control to change the tv channel",
          target_extents=(180.0, 48.0, 20.0), source="estimate: a 180 x 48 x 20 tv remote with batteries, 120 g")
def _remote():
    return [pr.prism(pr.rounded_rect(180.0, 48.0, 10.0), 0.0, 20.0)]


@register("soda_can", category=_CAT, material="metal", mass=0.370, color_name="red", shape="cylinder",
          synonyms=("can", "soda can", "soda", "coke", "cola", "drink can", "tin can", "beer can"),
          description="a can of soda to drink",
          target_extents=(66.0, 66.0, 122.0), source="estimate: a full 355 ml can, 66 x 122, 370 g")
def _soda_can():
    return [
        pr.frustum(27.0, 33.0, 0.0, 8.0, segments=24),
        pr.cylinder(33.0, 8.0, 110.0, segments=24),
        pr.frustum(33.0, 27.0, 110.0, 122.0, segments=24),
    ]
