"""The kinematic tree of a robot: a frozen pytree parsed once from an MJCF.

``KinematicTree`` holds what forward kinematics, geom/site frames and the
hand's actuator coupling need, with MuJoCo's own field names and body order
(body 0 is the world body, parents precede children). Structure is static
(hashable Python ints/tuples, part of the pytree's tree definition, so it
never becomes a tracer); values are ``jax.Array`` leaves (traced under
``jit``). Build one with ``edgs_jax.robots`` (``load_mjcf``,
``inspire_hand()``, ``ur5()``, ``ur5_with_hand()``); kernels take it as
their first argument.

Coupling: joint ``j`` driven by actuator ``a = coupling_actuator[j]``
(-1: none) sits at ``coupling_coef[j, 0] + coupling_coef[j, 1] * ctrl[a]``
once the position servos and the equality constraints have settled; a
directly actuated joint has coefficients (0, 1), a joint tied to it by an
equality ``joint`` constraint (linear polycoef) its offset and ratio.
"""

from __future__ import annotations

import dataclasses
from enum import IntEnum

import jax


class JointType(IntEnum):
    """MuJoCo's joint types (``mjtJoint``)."""

    FREE = 0
    BALL = 1
    SLIDE = 2
    HINGE = 3


class GeomType(IntEnum):
    """MuJoCo's geom types (``mjtGeom``) used by our models."""

    PLANE = 0
    HFIELD = 1
    SPHERE = 2
    CAPSULE = 3
    ELLIPSOID = 4
    CYLINDER = 5
    BOX = 6
    MESH = 7


# Fields that are structure (static, hashable) rather than array values.
_STATIC_FIELDS = (
    "mjcf_path",
    "nq",
    "body_names",
    "body_parentid",
    "body_jntids",
    "jnt_names",
    "jnt_type",
    "jnt_qposadr",
    "jnt_bodyid",
    "geom_names",
    "geom_type",
    "geom_bodyid",
    "site_names",
    "site_bodyid",
    "actuator_names",
    "actuator_jntid",
    "coupling_actuator",
)


@dataclasses.dataclass(frozen=True, eq=False)
class KinematicTree:
    """A robot's kinematic tree (shapes: nbody bodies, njnt joints, nq qpos, ngeom, nsite, nu actuators).

    Static structure: ``mjcf_path`` (model file), ``nq``; names of bodies,
    joints, geoms, sites, actuators (tuples of str); ``body_parentid``
    (nbody,), ``body_jntids`` (nbody,) tuple of joint ids per body;
    ``jnt_type`` (njnt,) ``JointType``; ``jnt_qposadr``, ``jnt_bodyid``
    (njnt,); ``geom_type``, ``geom_bodyid`` (ngeom,); ``site_bodyid``
    (nsite,); ``actuator_jntid`` (nu,); ``coupling_actuator`` (njnt,).

    Values (``jax.Array``, metres / radians / kg): ``body_pos`` (nbody, 3)
    and ``body_quat`` (nbody, 4) offset from the parent; ``body_mass``
    (nbody,); ``jnt_pos`` (njnt, 3) anchor and ``jnt_axis`` (njnt, 3) unit
    axis in the body frame; ``jnt_range`` (njnt, 2); ``qpos0`` (nq,)
    reference configuration; ``geom_pos`` (ngeom, 3), ``geom_quat``
    (ngeom, 4), ``geom_size`` (ngeom, 3) in MuJoCo's per-type meaning;
    ``site_pos`` (nsite, 3), ``site_quat`` (nsite, 4); ``actuator_ctrlrange``
    (nu, 2); ``coupling_coef`` (njnt, 2) (see the module docstring).
    """

    mjcf_path: str
    nq: int
    body_names: tuple
    body_parentid: tuple
    body_jntids: tuple
    jnt_names: tuple
    jnt_type: tuple
    jnt_qposadr: tuple
    jnt_bodyid: tuple
    geom_names: tuple
    geom_type: tuple
    geom_bodyid: tuple
    site_names: tuple
    site_bodyid: tuple
    actuator_names: tuple
    actuator_jntid: tuple
    coupling_actuator: tuple
    body_pos: jax.Array
    body_quat: jax.Array
    body_mass: jax.Array
    jnt_pos: jax.Array
    jnt_axis: jax.Array
    jnt_range: jax.Array
    qpos0: jax.Array
    geom_pos: jax.Array
    geom_quat: jax.Array
    geom_size: jax.Array
    site_pos: jax.Array
    site_quat: jax.Array
    actuator_ctrlrange: jax.Array
    coupling_coef: jax.Array

    @property
    def nbody(self) -> int:
        return len(self.body_names)

    @property
    def njnt(self) -> int:
        return len(self.jnt_names)

    @property
    def ngeom(self) -> int:
        return len(self.geom_names)

    @property
    def nsite(self) -> int:
        return len(self.site_names)

    @property
    def nu(self) -> int:
        return len(self.actuator_names)

    def body_id(self, name: str) -> int:
        """Index of the body ``name`` (raises ``KeyError`` naming the valid bodies)."""
        return _index(self.body_names, name, "body")

    def joint_id(self, name: str) -> int:
        """Index of the joint ``name``."""
        return _index(self.jnt_names, name, "joint")

    def geom_id(self, name: str) -> int:
        """Index of the geom ``name``."""
        return _index(self.geom_names, name, "geom")

    def site_id(self, name: str) -> int:
        """Index of the site ``name``."""
        return _index(self.site_names, name, "site")

    def actuator_id(self, name: str) -> int:
        """Index of the actuator ``name``."""
        return _index(self.actuator_names, name, "actuator")

    def __repr__(self) -> str:
        return (
            f"KinematicTree({self.mjcf_path!r}: nbody={self.nbody}, njnt={self.njnt}, nq={self.nq}, "
            f"ngeom={self.ngeom}, nsite={self.nsite}, nu={self.nu})"
        )


def _index(names: tuple, name: str, kind: str) -> int:
    try:
        return names.index(name)
    except ValueError:
        raise KeyError(f"no {kind} named {name!r}; the model has {list(names)}") from None


_VALUE_FIELDS = tuple(f.name for f in dataclasses.fields(KinematicTree) if f.name not in _STATIC_FIELDS)

jax.tree_util.register_dataclass(KinematicTree, data_fields=list(_VALUE_FIELDS), meta_fields=list(_STATIC_FIELDS))
