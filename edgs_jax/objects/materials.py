"""The one material table: material class -> friction coefficient ``mu``.

``mu`` is the dry static (Coulomb) coefficient between the material and the
hand's rubber-like fingertip pads, the figure the paper's a-priori table
supplies to the force-closure filter and the figure MuJoCo gets as sliding
friction in verification.

Sourcing: mid-range picks from published dry static friction tables
(engineering handbooks' friction-coefficient tables list rubber on wood,
cardboard, metal and glass at roughly 0.5-0.9, polymers on polymers at
0.3-0.5), lowered by about 0.1-0.2 for smooth, glazed or waxy surfaces and
raised for foam and rubber. Treat each value as +-0.2: real pads, dust and
moisture move friction that much. Grasping work commonly uses mu in 0.3-1.0.
"""

from __future__ import annotations

from dataclasses import dataclass

from edgs_jax.errors import InputError


@dataclass(frozen=True)
class Material:
    """A material class: ``name``, friction ``mu`` against the fingertip pads, a ``note``."""

    name: str
    mu: float
    note: str


MATERIALS: dict[str, Material] = {
    m.name: m
    for m in (
        Material("plastic", 0.5, "moulded PP/PE/PET bottles, toys; rubber on smooth plastic ~0.4-0.6"),
        Material("cardboard", 0.55, "printed paperboard boxes and tubes; rubber on cardboard ~0.5-0.6"),
        Material("paper", 0.6, "paper towel / tissue, soft and slightly rough"),
        Material("metal", 0.45, "tinplate or aluminium cans, painted or lacquered; rubber on steel ~0.4-0.6"),
        Material("wood", 0.6, "planed, unvarnished wood; rubber on wood ~0.5-0.7"),
        Material("glass", 0.4, "smooth dry glass; rubber on dry glass ~0.4-0.6, far less when wet"),
        Material("ceramic", 0.45, "glazed ceramic, similar to glass"),
        Material("fruit_skin", 0.45, "waxy fruit and vegetable skins (apple, citrus, tomato, cucumber)"),
        Material("foam", 0.9, "open-cell sponge foam, high grip"),
        Material("rubber", 1.0, "rubber or silicone on rubber pads"),
        Material("fabric", 0.65, "cloth and cloth-backed tape"),
    )
}


def material(name: str) -> Material:
    """The material class ``name``; unknown names raise naming the valid ones."""
    if name not in MATERIALS:
        raise InputError(f"unknown material {name!r}; valid materials: {', '.join(MATERIALS)}")
    return MATERIALS[name]
