"""Robot models: our MJCF files parsed once into frozen ``KinematicTree`` pytrees.

- ``inspire_hand()``: the Inspire RH56 right hand, ``models/inspire_right.xml``
  (root body ``hand`` = the wrist mount, fixed at the origin).
- ``inspire_hand_points(spacings)``: its ``hand_points``, kept beside the
  compilation cache (``_cache.stored_arrays``).
- ``ur5()``: the UR5 arm, ``models/ur5.xml`` (site ``flange`` = DH frame 6).
- ``ur5_with_hand()``: the arm with the hand on its flange,
  ``models/ur5_inspire.xml`` (hand root frame = flange frame, no adapter
  offset). That file is generated from the two others by
  ``compose_ur5_inspire_xml()``; ``write_ur5_inspire_xml()`` rewrites it.

Each loader is cached: the same object comes back on every call. The
structure/value split and the field meanings are documented on
``edgs_kernels.KinematicTree``; MuJoCo's compiled model is the parser, so
body offsets, axes, limits and frames are exactly MuJoCo's. Values are
stored in JAX's default float type at the first call (float64 only when
``jax_enable_x64`` is on by then). In the combined model the hand's joints
are qpos[6:18] in the hand model's order: ``hand_qpos(inspire_hand(), h)``.
"""

from __future__ import annotations

import copy
import functools
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from edgs_jax.errors import ModelError
from edgs_kernels.hand import hand_qpos
from edgs_kernels.hand_points import (DEFAULT_BOX_SPACING, DEFAULT_CAPSULE_SPACING, INSPIRE_CLOSING, HandPoints,
                                      hand_points)
from edgs_kernels.kinematic_tree import JointType, KinematicTree

HAND_FILE = "inspire_right.xml"
UR5_FILE = "ur5.xml"
UR5_HAND_FILE = "ur5_inspire.xml"
FLANGE_SITE = "flange"
HAND_ROOT = "hand"


def model_path(name: str) -> Path:
    """Path of a model file shipped in ``edgs_jax/models``."""
    path = Path(str(resources.files("edgs_jax.models") / name))
    if not path.is_file():
        raise ModelError(f"model file {name!r} is missing from edgs_jax/models (have {sorted(_model_files())})")
    return path


def _model_files() -> list[str]:
    return [p.name for p in Path(str(resources.files("edgs_jax.models"))).glob("*.xml")]


@functools.cache
def inspire_hand() -> KinematicTree:
    """The Inspire RH56 right hand (12 hinge joints, 6 actuators, sites palm and *_tip)."""
    return load_mjcf(model_path(HAND_FILE))


@functools.cache
def inspire_hand_points(capsule_spacing: float = DEFAULT_CAPSULE_SPACING,
                        box_spacing: float = DEFAULT_BOX_SPACING) -> HandPoints:
    """``hand_points(inspire_hand(), INSPIRE_CLOSING, capsule_spacing, box_spacing)``, read back from the
    artefact cache where a process made it before (``_cache.stored_arrays``: made eagerly, it loads
    some 80 small compiled programs); the same values to the bit."""
    from edgs_jax._cache import stored_arrays

    def compute() -> dict:
        p = hand_points(inspire_hand(), INSPIRE_CLOSING, capsule_spacing, box_spacing)
        return {"local": p.local, "radius": p.radius, **{f: np.asarray(getattr(p, f), np.int64) for f in _INDEX_FIELDS}}

    key = (INSPIRE_CLOSING, float(capsule_spacing), float(box_spacing), bool(jax.config.jax_enable_x64))
    arrays = stored_arrays("inspire_hand_points", key, compute)
    return HandPoints(local=jnp.asarray(arrays["local"]), radius=jnp.asarray(arrays["radius"]),
                      **{f: tuple(int(i) for i in arrays[f]) for f in _INDEX_FIELDS})


_INDEX_FIELDS = ("body", "geom", "group", "prev", "next", "closing", "approach")  # HandPoints' static tuples


@functools.cache
def ur5() -> KinematicTree:
    """The UR5 arm (6 hinge joints, 6 position actuators, site ``flange``)."""
    return load_mjcf(model_path(UR5_FILE))


@functools.cache
def ur5_with_hand() -> KinematicTree:
    """The UR5 with the Inspire hand on its flange (18 joints: arm 0..5, hand 6..17; 12 actuators)."""
    return load_mjcf(model_path(UR5_HAND_FILE))



@functools.cache
def _hand_qpos_batch():
    hand = inspire_hand()
    return jax.jit(jax.vmap(lambda h: hand_qpos(hand, h)))


def hand_joint_angles(h: np.ndarray) -> np.ndarray:
    """Inspire hand joint angles (N, 12) float64 at which the servos settle for commands h (N, 6).

    The batch is padded to the next power of two (rows are independent: the same values), so a process
    compiles a handful of shapes, not one per N (each costs 0.05-0.3 s on a loaded 2-core machine).
    """
    h = np.asarray(h, dtype=np.float64).reshape(-1, 6)
    n = len(h)
    padded = np.concatenate([h, np.zeros(((1 << max(n - 1, 0).bit_length()) - n, 6))])
    return np.asarray(_hand_qpos_batch()(jnp.asarray(padded)), dtype=np.float64)[:n]  # (n, 12)


def load_mjcf(path: str | Path) -> KinematicTree:
    """Parses an MJCF file with MuJoCo into a ``KinematicTree`` (raises ``ModelError`` on a bad model)."""
    path = Path(path)
    try:
        m = mujoco.MjModel.from_xml_path(str(path))
    except (ValueError, FileNotFoundError) as exc:
        raise ModelError(f"MuJoCo could not load {path}: {exc}") from exc
    return from_mjmodel(m, str(path.resolve()))


def from_mjmodel(m: mujoco.MjModel, mjcf_path: str) -> KinematicTree:
    """A ``KinematicTree`` of a compiled ``MjModel`` (``mjcf_path`` names the file it came from)."""
    if m.nmocap:
        raise ModelError(f"{mjcf_path}: mocap bodies are not supported by the kinematics kernels")
    actuator_jntid = _actuator_joints(m, mjcf_path)
    coupling_actuator, coupling_coef = _coupling(m, actuator_jntid, mjcf_path)
    obj = mujoco.mjtObj

    def names(kind, n):
        return tuple(mujoco.mj_id2name(m, kind, i) or "" for i in range(n))

    def arr(x):
        return jnp.asarray(np.array(x, dtype=np.float64))

    return KinematicTree(
        mjcf_path=mjcf_path,
        nq=int(m.nq),
        body_names=names(obj.mjOBJ_BODY, m.nbody),
        body_parentid=tuple(int(p) for p in m.body_parentid),
        body_jntids=tuple(tuple(range(int(a), int(a) + int(n))) for a, n in zip(m.body_jntadr, m.body_jntnum)),
        jnt_names=names(obj.mjOBJ_JOINT, m.njnt),
        jnt_type=tuple(JointType(int(t)) for t in m.jnt_type),
        jnt_qposadr=tuple(int(a) for a in m.jnt_qposadr),
        jnt_bodyid=tuple(int(b) for b in m.jnt_bodyid),
        geom_names=names(obj.mjOBJ_GEOM, m.ngeom),
        geom_type=tuple(int(t) for t in m.geom_type),
        geom_bodyid=tuple(int(b) for b in m.geom_bodyid),
        site_names=names(obj.mjOBJ_SITE, m.nsite),
        site_bodyid=tuple(int(b) for b in m.site_bodyid),
        actuator_names=names(obj.mjOBJ_ACTUATOR, m.nu),
        actuator_jntid=actuator_jntid,
        coupling_actuator=coupling_actuator,
        body_pos=arr(m.body_pos),
        body_quat=arr(m.body_quat),
        body_mass=arr(m.body_mass),
        jnt_pos=arr(m.jnt_pos),
        jnt_axis=arr(m.jnt_axis),
        jnt_range=arr(m.jnt_range),
        qpos0=arr(m.qpos0),
        geom_pos=arr(m.geom_pos),
        geom_quat=arr(m.geom_quat),
        geom_size=arr(m.geom_size),
        site_pos=arr(m.site_pos),
        site_quat=arr(m.site_quat),
        actuator_ctrlrange=arr(m.actuator_ctrlrange),
        coupling_coef=arr(coupling_coef),
    )


def _actuator_joints(m: mujoco.MjModel, path: str) -> tuple:
    """Joint of each actuator; every actuator must drive one joint with gear 1."""
    joints = []
    for i in range(m.nu):
        if m.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_JOINT or m.actuator_gear[i, 0] != 1.0:
            raise ModelError(f"{path}: actuator {m.actuator(i).name!r} must drive a joint with gear 1")
        joints.append(int(m.actuator_trnid[i, 0]))
    return tuple(joints)


def _coupling(m: mujoco.MjModel, actuator_jntid: tuple, path: str) -> tuple[tuple, np.ndarray]:
    """Per joint: the actuator driving it (-1 none) and (offset, ratio) on that actuator's ctrl."""
    actuator = [-1] * m.njnt
    coef = np.zeros((m.njnt, 2))
    for a, j in enumerate(actuator_jntid):
        actuator[j], coef[j] = a, (0.0, 1.0)
    for e in range(m.neq):
        if m.eq_type[e] != mujoco.mjtEq.mjEQ_JOINT or not m.eq_active0[e]:
            continue
        j1, j2 = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
        poly = m.eq_data[e, :5]
        if j2 < 0 or np.any(poly[2:] != 0.0) or actuator[j2] < 0 or actuator[j1] >= 0:
            raise ModelError(
                f"{path}: equality {m.eq(e).name!r} must tie an unactuated joint linearly "
                "(polycoef a0 a1 0 0 0) to an actuated one"
            )
        # MuJoCo: q1 - q1_0 = a0 + a1 * (q2 - q2_0), with q2 = c0 + c1 * ctrl.
        x0, y0 = m.qpos0[m.jnt_qposadr[j2]], m.qpos0[m.jnt_qposadr[j1]]
        c0, c1 = coef[j2]
        actuator[j1] = actuator[j2]
        coef[j1] = (y0 + poly[0] + poly[1] * (c0 - x0), poly[1] * c1)
    return tuple(actuator), coef


def compose_ur5_inspire_xml() -> str:
    """The text of ``ur5_inspire.xml``: ``ur5.xml`` with ``inspire_right.xml``'s hand on the flange.

    Plain XML surgery, so every number is copied verbatim: the hand's root
    body goes into the flange site's body at the site's pose (hand frame =
    flange frame); the hand's defaults, equality constraints and actuators
    are appended after the arm's (actuators: arm 0..5, hand 6..11).
    """
    arm = ET.parse(model_path(UR5_FILE)).getroot()
    hand = ET.parse(model_path(HAND_FILE)).getroot()
    arm.set("model", "ur5_inspire")
    site_parent, site = _find_site(arm, FLANGE_SITE)
    hand_body = copy.deepcopy(_find_body(hand, HAND_ROOT))
    for attr in ("pos", "quat"):
        if site.get(attr) is not None:
            hand_body.set(attr, site.get(attr))
    site_parent.append(hand_body)
    for section in hand:
        if section.tag in ("compiler", "option", "worldbody"):
            continue
        target = arm.find(section.tag)
        if target is None:
            target = ET.SubElement(arm, section.tag)
        target.extend(copy.deepcopy(list(section)))
    ET.indent(arm, space="  ")
    header = (
        f"<!--\n  Generated by edgs_jax.robots.compose_ur5_inspire_xml() from {UR5_FILE} and {HAND_FILE}:\n"
        f"  do not edit; edit those two files and run edgs_jax.robots.write_ur5_inspire_xml().\n"
        f"  The hand's root body `{HAND_ROOT}` sits at the site `{FLANGE_SITE}` (hand frame = flange\n"
        f"  frame: hand +z = flange z, no adapter offset). Model notes: see the two source files.\n-->\n"
    )
    return header + ET.tostring(arm, encoding="unicode") + "\n"


def write_ur5_inspire_xml(path: str | Path | None = None) -> Path:
    """Writes ``compose_ur5_inspire_xml()`` to ``path`` (default: the shipped ``ur5_inspire.xml``)."""
    path = Path(path) if path is not None else Path(str(resources.files("edgs_jax.models") / UR5_HAND_FILE))
    path.write_text(compose_ur5_inspire_xml())
    return path


def _find_site(root: ET.Element, name: str) -> tuple[ET.Element, ET.Element]:
    for parent in root.iter("body"):
        for site in parent.findall("site"):
            if site.get("name") == name:
                return parent, site
    raise ModelError(f"no site named {name!r} in the arm model")


def _find_body(root: ET.Element, name: str) -> ET.Element:
    for body in root.iter("body"):
        if body.get("name") == name:
            return body
    raise ModelError(f"no body named {name!r} in the hand model")
