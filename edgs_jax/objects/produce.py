"""Fruit and vegetables of the paper's application scenarios, from convex parts.

Banana, apple, orange and lemon follow YCB (011, 013, 017, 014; mesh extents
and masses in the hardware facts, section 5): YCB's are light plastic
replicas, and their masses are kept. The rest are estimates of real produce
(sizes of typical supermarket items, masses from a density of about
0.6-1.0 g/cm^3), marked "estimate" in ``source``. Elongated items lie on the
table along x. Build frame: millimetres, z up, bottom at 0.
"""

from __future__ import annotations

import numpy as np

from edgs_jax.objects import primitives as pr
from edgs_jax.objects.model import register


def _stem(z0: float, z1: float, radius: float = 2.0, x: float = 0.0):
    return pr.cylinder(radius, z0, z1, segments=8, xy=(x, 0.0))


@register("banana", category="fruit", material="fruit_skin", mass=0.066, color_name="yellow", shape="curved",
          synonyms=("banana", "plantain"),
          description="a sweet fruit to peel and eat",
          target_extents=(None, 178.4, 36.7),
          source="YCB 011_banana: mesh 108.9 x 178.4 x 36.7, 66 g (replica); an arc of tapered capsules 178 long "
                 "and 36.7 thick; its bow (x about 65) is not targeted: the mesh's 108.9 looks like a banana lying "
                 "diagonally in its file")
def _banana():
    radius, chord, sagitta = 18.35, 156.0, 32.0
    bend = (0.25 * chord**2 + sagitta**2) / (2.0 * sagitta)  # radius of the centre-line arc
    half = np.arcsin(0.5 * chord / bend)
    theta = np.linspace(-half, half, 7)
    centre_line = np.stack([bend * np.cos(theta) - bend, bend * np.sin(theta), np.full(7, radius)], -1)
    radii = radius * np.array([0.55, 0.85, 1.0, 1.0, 1.0, 0.85, 0.6])
    return [pr.capsule(centre_line[i], centre_line[i + 1], radii[i], radii[i + 1]) for i in range(6)]


@register("apple", category="fruit", material="fruit_skin", mass=0.068, color_name="red", shape="sphere",
          synonyms=("apple",), description="a crunchy fruit to eat",
          target_extents=(75.4, 74.9, 71.9), source="YCB 013_apple: mesh 75.4 x 74.9 x 71.9, 68 g (replica)")
def _apple():
    return [pr.ellipsoid((37.7, 37.45, 33.0), (0.0, 0.0, 33.0)), _stem(60.0, 71.9)]


@register("orange", category="fruit", material="fruit_skin", mass=0.047, color_name="orange", shape="sphere",
          synonyms=("orange", "mandarin", "citrus"), description="a juicy citrus fruit to peel and eat",
          target_extents=(72.2, 74.0, 71.4), source="YCB 017_orange: mesh 72.2 x 74.0 x 71.4, 47 g (replica)")
def _orange():
    return [pr.ellipsoid((36.1, 37.0, 35.7), (0.0, 0.0, 35.7))]


@register("lemon", category="fruit", material="fruit_skin", mass=0.029, color_name="yellow", shape="ellipsoid",
          synonyms=("lemon", "lime", "citrus"), description="a sour citrus fruit for cooking or drinks",
          target_extents=(60.6, 59.3, 53.0),
          source="YCB 014_lemon: mesh 60.6 x 59.3 x 53.0, 29 g (replica); tips along x")
def _lemon():
    return [pr.ellipsoid((27.0, 29.65, 26.5), (0.0, 0.0, 26.5)),
            pr.capsule((-24.0, 0.0, 26.5), (24.0, 0.0, 26.5), 6.0, 6.0)]


@register("pear", category="fruit", material="fruit_skin", mass=0.170, color_name="green", shape="pear",
          synonyms=("pear",), description="a sweet juicy fruit to eat",
          target_extents=(70.0, 70.0, 105.0), source="estimate: a 70 x 105 pear (with stem), 170 g")
def _pear():
    # A flat base 32 mm across (inside the belly, which meets the table at one point): standing on the
    # belly alone, the pear's centre of mass lies above its centre of curvature and it toppled 7.7 cm
    # within 1 s of a settled scene being rebuilt for the robot.
    return [pr.ellipsoid(35.0, (0.0, 0.0, 35.0)), pr.ellipsoid((23.0, 23.0, 28.0), (0.0, 0.0, 66.0)),
            _stem(90.0, 105.0), pr.cylinder(16.0, 0.0, 6.0, segments=16)]


@register("peach", category="fruit", material="fruit_skin", mass=0.150, color_name="pink", shape="sphere",
          synonyms=("peach", "nectarine", "apricot"), description="a soft sweet fruit to eat",
          target_extents=(66.0, 64.0, 62.0), source="estimate: a 66 mm peach, 150 g")
def _peach():
    return [pr.ellipsoid((33.0, 32.0, 31.0), (0.0, 0.0, 31.0))]


@register("plum", category="fruit", material="fruit_skin", mass=0.065, color_name="purple", shape="sphere",
          synonyms=("plum", "prune"), description="a small sweet fruit to eat",
          target_extents=(52.0, 50.0, 50.0), source="estimate: a 52 mm plum, 65 g")
def _plum():
    return [pr.ellipsoid((26.0, 25.0, 25.0), (0.0, 0.0, 25.0))]


@register("strawberry", category="fruit", material="fruit_skin", mass=0.018, color_name="red", shape="cone",
          synonyms=("strawberry", "berry"), description="a small sweet berry to eat",
          target_extents=(45.0, 32.0, 32.0), source="estimate: a 32 x 45 strawberry lying on its side, 18 g")
def _strawberry():
    cap = pr.sphere_points(16.0, (0.0, 0.0, 16.0))
    return [pr.hull(np.concatenate([cap, [[29.0, 0.0, 16.0]]]))]


@register("carrot", category="vegetable", material="fruit_skin", mass=0.065, color_name="orange", shape="cone",
          synonyms=("carrot",), description="a crunchy root vegetable to eat or cook",
          target_extents=(175.0, 30.0, 30.0),
          source="facts' estimate 25-35 x 150-200, 50-80 g: a 30 x 175 tapered carrot, 65 g")
def _carrot():
    return [pr.capsule((-72.0, 0.0, 15.0), (84.0, 0.0, 15.0), 15.0, 4.0)]


@register("potato", category="vegetable", material="fruit_skin", mass=0.180, color_name="brown", shape="ellipsoid",
          synonyms=("potato", "spud"), description="a starchy vegetable to cook",
          target_extents=(90.0, 62.0, 52.0), source="facts' estimate about 60 x 90, 150-250 g: 90 x 62 x 52, 180 g")
def _potato():
    return [pr.ellipsoid((45.0, 31.0, 26.0), (0.0, 0.0, 26.0))]


@register("tomato", category="vegetable", material="fruit_skin", mass=0.120, color_name="red", shape="sphere",
          synonyms=("tomato",), description="a juicy vegetable for salads and sauces",
          target_extents=(66.0, 66.0, 60.0), source="estimate: a 66 x 56 tomato with stem, 120 g")
def _tomato():
    return [pr.ellipsoid((33.0, 33.0, 28.0), (0.0, 0.0, 28.0)), _stem(50.0, 60.0, radius=3.0)]


@register("cucumber", category="vegetable", material="fruit_skin", mass=0.300, color_name="green",
          shape="cylinder", synonyms=("cucumber", "zucchini", "courgette"),
          description="a long green vegetable for salads",
          target_extents=(210.0, 45.0, 45.0), source="estimate: a 45 x 210 cucumber, 300 g")
def _cucumber():
    return [pr.capsule((-82.5, 0.0, 22.5), (82.5, 0.0, 22.5), 22.5)]


@register("eggplant", category="vegetable", material="fruit_skin", mass=0.300, color_name="purple", shape="pear",
          synonyms=("eggplant", "aubergine", "brinjal"), description="a vegetable to roast or grill",
          target_extents=(210.0, 76.0, 76.0), source="estimate: a 76 x 210 eggplant with stem, 300 g")
def _eggplant():
    return [pr.ellipsoid((58.0, 38.0, 38.0), (-40.0, 0.0, 38.0)),
            pr.capsule((0.0, 0.0, 38.0), (70.0, 0.0, 38.0), 30.0, 18.0),
            pr.capsule((80.0, 0.0, 38.0), (100.0, 0.0, 38.0), 5.0)]


@register("bell_pepper", category="vegetable", material="fruit_skin", mass=0.160, color_name="green",
          shape="irregular", synonyms=("bell pepper", "pepper", "capsicum", "paprika"),
          description="a crisp vegetable for salads and cooking",
          target_extents=(80.0, 80.0, 95.0), source="estimate: an 80 x 85 four-lobed pepper with stem, 160 g")
def _bell_pepper():
    lobes = [pr.ellipsoid((26.0, 26.0, 40.0), (20.0 * np.cos(a), 20.0 * np.sin(a), 40.0), rings=3)
             for a in 0.5 * np.pi * np.arange(4) + 0.25 * np.pi]
    return lobes + [pr.cylinder(5.0, 76.0, 95.0, segments=10)]


@register("corn", category="vegetable", material="fruit_skin", mass=0.250, color_name="yellow", shape="cylinder",
          synonyms=("corn", "corn cob", "maize", "sweetcorn"), description="an ear of corn to cook",
          target_extents=(190.0, 50.0, 50.0), source="estimate: a 50 x 190 tapered cob, 250 g")
def _corn():
    return [pr.capsule((-70.0, 0.0, 25.0), (75.0, 0.0, 25.0), 25.0, 20.0)]


@register("onion", category="vegetable", material="fruit_skin", mass=0.150, color_name="brown", shape="sphere",
          synonyms=("onion", "shallot"), description="a vegetable to chop for cooking",
          target_extents=(72.0, 72.0, 78.0), source="estimate: a 72 x 65 onion with its tip, 150 g")
def _onion():
    bulb = pr.sphere_points((36.0, 36.0, 32.5), (0.0, 0.0, 32.5))
    return [pr.hull(np.concatenate([bulb[bulb[:, 2] < 60.0], [[0.0, 0.0, 78.0]]]))]
