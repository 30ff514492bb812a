"""The 11 objects of the paper's single-object table, built from convex parts.

Figures (mm, g) from the project's hardware facts, section 5 (YCB object set,
Calli et al. 2015; masses from YCB SDF/JSON files). Where the nominal YCB
dimensions and the YCB mesh extents differ, each ``source`` says which was
chosen. Several YCB meshes are turned about z in their own files: the Spam
can's mesh box 102.1 x 60.1 is the nominal 97 x 50 box turned by 6 degrees,
the mustard's 97.2 x 66.6 is Drake's 90 x 52.2 collision box turned by 10
degrees, and the wooden block's 103.9 x 103.5 is the nominal 85 x 85 turned
by about 14 degrees (85 (cos 14 + sin 14) = 103); there the axis-aligned
nominal or Drake figures are used. Build frame: millimetres, z up, bottom at 0.
"""

from __future__ import annotations

import numpy as np

from edgs_jax.objects import primitives as pr
from edgs_jax.objects.model import register

_CAT = "paper_objects"


def _wheel(centre, radius: float, width: float, segments: int = 16):
    """Wheel: cylinder with its axis along y."""
    ring = pr.circle(radius, segments)
    points = [np.column_stack([ring[:, 0], np.full(segments, y), ring[:, 1]]) for y in (-0.5 * width, 0.5 * width)]
    return pr.hull(np.concatenate(points) + np.asarray(centre))


@register("pringles_can", category=_CAT, material="cardboard", mass=0.205, color_name="red", shape="cylinder",
          synonyms=("pringles", "chips", "crisps", "chips can", "crisps tube", "snack can", "potato chips"),
          description="a tube of potato chips, a snack to eat",
          target_extents=(76.0, 76.0, 245.0),
          source="YCB 001_chips_can: nominal 75 x 250, tsdf mesh 83.5 x 86.1 x 240.6 (bloated); "
                 "chose 76 x 245, within 10% of both; 205 g")
def _pringles_can():
    return [pr.cylinder(38.0, 0.0, 245.0, segments=28)]


@register("paper_towel_roll", category=_CAT, material="paper", mass=0.150, color_name="white", shape="cylinder",
          synonyms=("roll", "paper towel", "paper towels", "kitchen roll", "towel roll", "paper roll"),
          description="paper to wipe up a spill or dry your hands",
          target_extents=(120.0, 120.0, 280.0),
          source="not in YCB: estimate from the facts' paper-towel range (120 x 280, 42 mm core); "
                 "150 g is an estimate (the only sourced roll mass, 79 g, is a tissue roll)")
def _paper_towel_roll():
    return pr.tube(21.0, 60.0, 0.0, 280.0, segments=16, arc_points=3)


@register("tape", category=_CAT, material="plastic", mass=0.226, color_name="grey", shape="ring",
          synonyms=("duct tape", "tape roll", "roll of tape", "adhesive tape", "masking tape"),
          description="adhesive tape to stick things together",
          target_extents=(110.0, 110.0, 48.0),
          source="not in YCB: duct tape 48 wide, 76 core, 110 outside (facts' 100-120 range); 226 g duct tape "
                 "(Robo-Touch/PoseIt); lies flat on its side")
def _tape():
    return pr.tube(38.0, 55.0, 0.0, 48.0, segments=16, arc_points=3)


@register("cleanser_bottle", category=_CAT, material="plastic", mass=1.131, color_name="white", shape="bottle",
          synonyms=("cleaner", "cleanser", "bleach", "bleach cleanser", "soft scrub", "cleaning bottle", "detergent"),
          description="a cleaning product to scrub the sink or bathtub",
          target_extents=(98.0, 65.0, 250.0),
          source="YCB 021_bleach_cleanser: nominal 98 x 65 x 250 (mesh 102.4 x 67.7 x 250.6); 1131 g full bottle "
                 "(other repos' 302 and 479 g are emptier bottles)")
def _cleanser_bottle():
    body = pr.rounded_rect(98.0, 65.0, 24.0)
    return [
        pr.prism(body, 0.0, 175.0),
        pr.loft([(body, 175.0), (pr.circle(18.0, 16), 212.0)]),
        pr.cylinder(16.0, 211.0, 226.0, segments=16),
        pr.cylinder(19.0, 225.0, 250.0, segments=20),
    ]


@register("toy_airplane", category=_CAT, material="plastic", mass=0.570, color_name="yellow", shape="airplane",
          synonyms=("airplane", "aeroplane", "plane", "toy plane", "aircraft", "jet"),
          description="a toy airplane to play with",
          target_extents=(266.0, 280.0, 171.0),
          source="YCB 072 toy airplane kit, assembled about 171 x 266 x 280 and about 570 g (both recalled, "
                 "unconfirmed); length 266 along x, span 280 along y, height 171, standing on three wheels")
def _toy_airplane():
    parts = [
        pr.capsule((-108.0, 0.0, 85.0), (108.0, 0.0, 85.0), 25.0),  # fuselage
        pr.box((60.0, 280.0, 12.0), (15.0, 0.0, 80.0)),  # wings
        pr.box((40.0, 110.0, 8.0), (-100.0, 0.0, 92.0)),  # horizontal stabiliser
        pr.box((50.0, 8.0, 66.0), (-105.0, 0.0, 138.0)),  # fin
    ]
    for x, y in ((0.0, 50.0), (0.0, -50.0), (85.0, 0.0)):  # tricycle landing gear
        parts.append(pr.capsule((x, y, 78.0), (x, y, 15.0), 4.0))
        parts.append(_wheel((x, y, 15.0), 15.0, 12.0))
    return parts


@register("spray_bottle", category=_CAT, material="plastic", mass=1.022, color_name="blue", shape="bottle",
          synonyms=("sprayer", "spray", "windex", "glass cleaner", "spray cleaner", "trigger sprayer"),
          description="a trigger spray bottle of cleaner for windows",
          target_extents=(82.0, 98.0, 270.0),
          source="YCB 022_windex_bottle: nominal 80 x 105 x 270, mesh 82.7 x 95.4 x 269.8; chose 82 x 98 x 270 "
                 "(within 10% of both; the nozzle points along +y); 1022 g")
def _spray_bottle():
    body = pr.rounded_rect(82.0, 60.0, 20.0)
    return [
        pr.prism(body, 0.0, 185.0),
        pr.loft([(body, 185.0), (pr.circle(15.0, 16), 205.0)]),
        pr.cylinder(14.0, 204.0, 219.0, segments=16),
        pr.box((32.0, 62.0, 52.0), (0.0, 9.0, 244.0)),  # trigger head
        pr.box((16.0, 28.0, 14.0), (0.0, 54.0, 255.0)),  # nozzle
        pr.box((12.0, 14.0, 40.0), (0.0, 34.0, 205.0)),  # trigger
    ]


@register("mustard_bottle", category=_CAT, material="plastic", mass=0.603, color_name="yellow", shape="bottle",
          synonyms=("mustard", "french's mustard", "condiment", "condiment bottle", "sauce bottle", "squeeze bottle"),
          description="a squeeze bottle of mustard to put on food",
          target_extents=(90.0, 52.2, 191.3),
          source="YCB 006_mustard_bottle: Drake collision box 90 x 52.2 x 160.3 without cap, mesh height 191.3 with "
                 "cap (the mesh's 97.2 x 66.6 is that box turned 10 degrees; nominal 85 x 50 x 175 recalled); 603 g")
def _mustard_bottle():
    body = pr.rounded_rect(90.0, 52.2, 22.0)
    return [
        pr.prism(body, 0.0, 150.0),
        pr.loft([(body, 150.0), (pr.circle(15.0, 16), 165.0)]),
        pr.cylinder(16.0, 164.0, 180.0, segments=16),
        pr.frustum(9.0, 3.0, 179.0, 191.3, segments=12),  # nozzle
    ]


@register("spam_can", category=_CAT, material="metal", mass=0.370, color_name="blue", shape="box",
          synonyms=("spam", "potted meat", "potted meat can", "meat can", "canned meat", "soup can", "tin", "can"),
          description="a can of meat, food to eat",
          target_extents=(97.0, 50.0, 82.0),
          source="YCB 010_potted_meat_can: nominal 97 x 50 x 82 (cross-checked; the mesh's 102.1 x 60.1 x 83.5 is "
                 "that box turned 6 degrees); 370 g")
def _spam_can():
    return [pr.prism(pr.rounded_rect(97.0, 50.0, 10.0), 0.0, 82.0)]


@register("wooden_block", category=_CAT, material="wood", mass=0.729, color_name="beige", shape="box",
          synonyms=("block", "wood block", "wooden brick", "wooden box", "timber"),
          description="a block of wood to build or stack with",
          target_extents=(85.0, 85.0, 200.0),
          source="YCB 036_wood_block: nominal 85 x 85 x 200 (the mesh's 103.9 x 103.5 x 206 is that box turned about "
                 "14 degrees; 729 g gives 0.50 g/cm^3, pine); 729 g")
def _wooden_block():
    return [pr.box((85.0, 85.0, 200.0), (0.0, 0.0, 100.0))]


# Pitcher profile (z, outer radius) in mm: base, belly, shoulder, mouth; wall 3.5 mm, bottom 5 mm.
_PITCHER_PROFILE = ((5.0, 56.1), (70.0, 70.0), (170.0, 62.0), (242.0, 56.0))
_PITCHER_WALL = 3.5


def _pitcher_radius(z: float) -> float:
    zs, rs = zip(*_PITCHER_PROFILE)
    return float(np.interp(z, zs, rs))


@register("pitcher", category=_CAT, material="plastic", mass=0.178, color_name="blue", shape="cylinder",
          synonyms=("jug", "water jug", "pitcher", "carafe"),
          description="a jug to pour water or juice from",
          target_extents=(None, 144.8, 242.4),
          source="YCB 019_pitcher_base: mesh 149.1 x 144.8 x 242.4 with the handle, nominal 108 x 235; body 140 wide "
                 "(belly, mesh y) narrowing to a 112 mouth (nominal 108), height 242.4; the handle along +x leaves a "
                 "21 mm finger gap, so x is about 170, not the mesh's 149.1 (not targeted); no spout; 178 g empty")
def _pitcher():
    parts = [pr.frustum(55.0, _PITCHER_PROFILE[0][1], 0.0, _PITCHER_PROFILE[0][0], segments=32)]
    for (z0, r0), (z1, r1) in zip(_PITCHER_PROFILE[:-1], _PITCHER_PROFILE[1:]):
        parts += pr.tube(r0 - _PITCHER_WALL, r0, z0, z1, r1 - _PITCHER_WALL, r1, segments=16, arc_points=3)
    top, bottom = 215.0, 86.0
    handle = np.array([
        [_pitcher_radius(top) + 4.0, 0.0, top], [80.0, 0.0, 212.0], [90.0, 0.0, 190.0], [92.0, 0.0, 150.0],
        [88.0, 0.0, 110.0], [80.0, 0.0, 92.0], [_pitcher_radius(bottom) + 4.0, 0.0, bottom],
    ])
    return parts + pr.capsule_chain(handle, 7.0)


@register("mug", category=_CAT, material="plastic", mass=0.118, color_name="red", shape="cylinder",
          synonyms=("cup", "mug", "coffee mug", "coffee cup", "tea cup", "tea mug"),
          description="something to drink coffee or tea from",
          target_extents=(117.0, 93.1, 81.3),
          source="YCB 025_mug: mesh 117.0 x 93.1 x 81.3 with the handle (nominal 80 x 82); body 90 wide, wall 4, "
                 "bottom 6, handle along +x with a 19 mm finger gap; 118 g")
def _mug():
    radius, height = 45.0, 81.3
    parts = [pr.cylinder(radius, 0.0, 6.0, segments=32)]
    parts += pr.tube(radius - 4.0, radius, 6.0, height, segments=16, arc_points=3)
    bend = pr.arc(18.0, 0.5 * np.pi, -0.5 * np.pi, 7, centre=(52.0, 0.0, 42.0), plane="xz")
    handle = np.concatenate([[[radius + 3.0, 0.0, 60.0]], bend, [[radius + 3.0, 0.0, 24.0]]])
    return parts + pr.capsule_chain(handle, 6.0)
