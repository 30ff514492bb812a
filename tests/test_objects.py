"""Object set: dimensions and masses against the hardware facts, watertight meshes,
convex parts whose union is the mesh, determinism, colours and materials."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from edgs_jax import objects
from edgs_jax.errors import InputError
from edgs_jax.objects import model as object_model
from edgs_jax.objects.sdf import inside_parts
from mesh_reference import winding_number

# Object dimensions must be within this fraction of the chosen figure.
EXTENT_TOLERANCE = 0.10
# Centre of mass at the origin, metres.
COM_TOLERANCE = 1e-9
# Fraction of sampled points where "inside a part" and "inside the mesh" may disagree.
UNION_DISAGREEMENT = 0.002
UNION_SAMPLES = 1500

# The facts' figures (hardware facts section 5), mm and kg, for the figure each object follows.
FACTS = {
    "pringles_can": ((75.0, 75.0, 250.0), 0.205),  # nominal; the tsdf mesh is 83.5 x 86.1 x 240.6
    "tape": ((110.0, 110.0, 48.0), 0.226),  # 48 wide, 100-120 outside: midpoint
    "cleanser_bottle": ((98.0, 65.0, 250.0), 1.131),
    "spray_bottle": ((82.7, 95.4, 269.8), 1.022),  # mesh extents
    "mustard_bottle": ((90.0, 52.2, 191.3), 0.603),  # Drake box x, y; mesh height with cap
    "spam_can": ((97.0, 50.0, 82.0), 0.370),
    "wooden_block": ((85.0, 85.0, 200.0), 0.729),
    "pitcher": ((None, 144.8, 242.4), 0.178),
    "mug": ((117.0, 93.1, 81.3), 0.118),
    "toy_airplane": ((266.0, 280.0, 171.0), 0.570),
    "paper_towel_roll": ((None, None, 280.0), None),  # estimate range 110-150 x 280; mass not sourced
    "banana": ((None, 178.4, 36.7), 0.066),
    "apple": ((75.4, 74.9, 71.9), 0.068),
    "orange": ((72.2, 74.0, 71.4), 0.047),
    "lemon": ((60.6, 59.3, 53.0), 0.029),
    "cracker_box": ((158.0, 60.0, 210.0), None),
}


def test_categories_and_counts():
    assert len(objects.names("paper_objects")) == 11
    for category in ("fruit", "vegetable", "household"):
        assert len(objects.names(category)) >= 6
    assert sorted(objects.names()) == sorted(sum((objects.names(c) for c in objects.CATEGORIES), []))
    with pytest.raises(InputError, match="valid categories"):
        objects.names("toys")


@pytest.mark.parametrize("name", sorted(FACTS))
def test_dimensions_and_masses_match_facts(name):
    obj = objects.get(name)
    extents_mm, mass = FACTS[name]
    for axis, (got, want) in enumerate(zip(obj.extents * 1000.0, extents_mm)):
        if want is not None:
            assert abs(got / want - 1.0) <= EXTENT_TOLERANCE, f"{name} axis {axis}: {got:.1f} mm vs {want} mm"
    if mass is not None:
        assert obj.mass == pytest.approx(mass)


@pytest.mark.parametrize("name", objects.names())
def test_mesh_is_a_centred_watertight_solid(name):
    obj = objects.get(name)
    spec = object_model._REGISTRY[name]
    for got, want in zip(obj.extents * 1000.0, spec.target_extents):
        if want is not None:
            assert abs(got / want - 1.0) <= EXTENT_TOLERANCE
    mesh = obj.mesh
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0.0
    assert np.abs(mesh.center_mass).max() < COM_TOLERANCE
    assert obj.rest_height == pytest.approx(-mesh.bounds[0, 2])
    assert np.all(np.linalg.eigvalsh(obj.inertia) > 0.0)
    assert obj.mass > 0.0 and obj.mu == objects.MATERIALS[obj.material].mu
    assert obj.rgba == objects.COLORS[obj.color_name] and obj.category in objects.CATEGORIES
    assert obj.synonyms and all(s == s.lower() for s in obj.synonyms)
    assert obj.description and obj.shape and " " not in obj.shape


@pytest.mark.parametrize("name", objects.names())
def test_parts_are_convex_and_their_union_is_the_mesh(name):
    obj = objects.get(name)
    for part in obj.parts:
        assert part.is_convex and part.is_watertight
        assert len(part.vertices) <= objects.MAX_HULL_VERTICES
        assert len(trimesh.convex.convex_hull(part.vertices).vertices) == len(part.vertices)
    assert sum(p.volume for p in obj.parts) >= obj.volume * (1.0 - 1e-9)  # overlaps only add
    rng = np.random.default_rng(len(name))
    lo, hi = obj.mesh.bounds
    points = rng.uniform(lo, hi, size=(UNION_SAMPLES, 3))
    disagree = np.mean(inside_parts(obj.parts, points) != (winding_number(obj.mesh, points) > 0.5))
    assert disagree <= UNION_DISAGREEMENT


@pytest.mark.parametrize("name", ["mug", "banana", "pitcher", "bell_pepper"])
def test_same_name_same_mesh(name):
    build = object_model._built.__wrapped__  # bypass the cache: build twice from scratch
    first, second = build(name), build(name)
    np.testing.assert_array_equal(first.mesh.vertices, second.mesh.vertices)
    np.testing.assert_array_equal(first.mesh.faces, second.mesh.faces)
    for a, b in zip(first.parts, second.parts):
        np.testing.assert_array_equal(a.vertices, b.vertices)
    assert objects.get(name) is objects.get(name)  # cached


def test_colour_variants_share_geometry():
    mug = objects.get("mug")
    blue = objects.get("mug", color="blue")
    assert blue.color_name == "blue" and blue.rgba == objects.COLORS["blue"]
    assert blue.mesh is mug.mesh and blue.parts is mug.parts and blue.mass == mug.mass
    assert objects.get("mug", color=mug.color_name) is mug
    with pytest.raises(InputError, match="valid colours: red"):
        objects.get("mug", color="chartreuse")


def test_unknown_object_names_the_valid_ones():
    with pytest.raises(InputError, match="valid objects: pringles_can, paper_towel_roll"):
        objects.get("teapot")


def test_material_table_is_complete_and_plausible():
    used = {objects.get(n).material for n in objects.names()}
    assert used <= set(objects.MATERIALS)
    for material in objects.MATERIALS.values():
        assert 0.1 <= material.mu <= 1.5 and material.note


def test_hollow_objects_are_open():
    """Containers and rolls are hollow: their solid volume is well below their hull's."""
    # (solid / hull volume) bounds: a 4 mm wall leaves about a quarter; the rolls' cores less.
    for name, bound in (("mug", 0.5), ("glass", 0.5), ("bowl", 0.5), ("pitcher", 0.5),
                        ("paper_towel_roll", 0.95), ("tape", 0.7)):
        mesh = objects.get(name).mesh
        assert mesh.volume < bound * mesh.convex_hull.volume, name
