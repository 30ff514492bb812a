"""Table scenes: a description, its MuJoCo model, cluttered sampling, rendering.

World frame (project convention): z up, origin at the centre of the table
top, the table top is the plane z = 0. The robot and the user stand on the
-x side looking toward +x, so "left" is +y, "right" is -y, "front" (near)
is -x and "back" (far) is +x.

- Table: a box whose top face is z = 0, ``Table.size`` (x, y) metres; a
  floor plane at z = -``Table.height``.
- Objects: free bodies. Collision geoms are the object's convex ``.parts``
  (geom group 3, hidden in renders, ``priority`` 1 so the object's ``mu``
  governs its contacts, condim 4 with torsional friction 0.02); the visual
  geom is ``.mesh`` (group 2, no collision). Body mass and inertia come
  from the object (mesh inertia scaled to ``.mass``). Elliptic friction
  cones, impratio 10, implicitfast, 2 ms steps (an attached robot model's
  own contact options replace these).
- Robot (``RobotMount``): none; the Inspire right hand fixed at
  ``robot_pose`` (pose of its root body; default ``HAND_POSE``: 0.25 m
  above the table at x = -0.60, behind its near edge, out of the camera's view,
  fingers toward +x, palm down); or the UR5 with the hand on its
  flange, base at ``robot_pose`` (default ``UR5_BASE_POSE``: world
  (-0.45, 0, 0), base x axis along world +x, i.e. facing the table).
  Robot names carry the prefix ``robot/``.
- Camera ``overhead``: default eye (-0.30, 0, 0.80) looking at
  (0.02, 0, 0), image top toward +x (a 22 degree tilt from straight down,
  seen from behind the robot), 640 x 480, fovy 50 degrees.
- Lights: a headlight (ambient 0.35, diffuse 0.25) and a directional light
  from above (diffuse 0.55), no shadows.
- Instance ids: placement ``k`` of ``Scene.objects`` has id ``k + 1``;
  id 0 is table, floor, robot or background.

Rendering uses ``mujoco.Renderer`` (headless with MUJOCO_GL=egl) and falls
back to ray casting (``mujoco.mj_multiRay``) for depth, ids and a Lambert-
shaded colour image where no GL context can be made.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from enum import IntEnum
from pathlib import Path

import mujoco
import numpy as np

from edgs_jax.errors import InputError, ModelError
from edgs_jax.perception.camera import MUJOCO_TO_OPENCV, Observation, intrinsics, look_at, pixel_rays

CAMERA_NAME = "overhead"
ROBOT_PREFIX = "robot/"
UR5_BASE_POSE = ((-0.45, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))  # (pos, quat wxyz)
HAND_POSE = ((-0.60, 0.0, 0.25), (0.7071067811865476, 0.0, 0.7071067811865476, 0.0))  # fingers +x, palm down
VISUAL_GROUP = 2
COLLISION_GROUP = 3
DROP_HEIGHT = 0.002  # objects start this far above their resting height (m)
TORSIONAL_FRICTION = 0.02
# Settling (``BuiltScene.settle``): an object slower than REST_SPEED m/s and turning slower than
# REST_SPIN rad/s is at rest (the slowest resting ones measured: a toy airplane 0.7 mm/s, a strawberry
# 0.03 rad/s; the fastest still moving a tomato, 1.1 mm/s); past the requested duration the scene is
# simulated on in windows of REST_WINDOW s while one still moves, MAX_SETTLE s in all at most.
REST_SPEED = 1e-3
REST_SPIN = 0.05
REST_WINDOW = 0.1
MAX_SETTLE = 3.0
# Physics options taken over from an attached robot model (e.g. elliptic cones, impratio 10).
_ROBOT_OPTIONS = ("cone", "impratio", "noslip_iterations", "iterations", "tolerance", "integrator")
# Specular, shininess of the MuJoCo material per material class (looks only).
_MATERIAL_LOOK = {"metal": (0.8, 0.9), "glass": (0.9, 0.95), "ceramic": (0.6, 0.7), "plastic": (0.45, 0.5),
                  "rubber": (0.1, 0.2), "wood": (0.1, 0.15), "paper": (0.05, 0.05), "cardboard": (0.05, 0.05)}
_DEFAULT_LOOK = (0.25, 0.3)

# A catalogue maps (name, colour or None) to an object model (see edgs_jax.objects).
Catalog = Callable[[str, "str | None"], object]


class RobotMount(IntEnum):
    """Which robot the scene holds."""

    NONE = 0
    HAND = 1  # Inspire right hand, root body fixed at robot_pose
    UR5_HAND = 2  # UR5 base at robot_pose, Inspire hand on the flange


@dataclass(frozen=True)
class ObjectPlacement:
    """One object instance: object-set name, colour variant, pose of its frame (centre of mass) in the world."""

    name: str
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    color: str | None = None


@dataclass(frozen=True)
class Table:
    """Table box: top face at z = 0, ``size`` (x, y) metres; the floor lies ``height`` below."""

    size: tuple[float, float] = (0.8, 1.0)
    height: float = 0.75
    thickness: float = 0.04
    rgba: tuple[float, float, float, float] = (0.62, 0.6, 0.57, 1.0)
    mu: float = 0.5


@dataclass(frozen=True)
class Camera:
    """Pinhole camera looking from ``eye`` at ``target``; ``up`` appears toward the image top."""

    eye: tuple[float, float, float] = (-0.30, 0.0, 0.80)
    target: tuple[float, float, float] = (0.02, 0.0, 0.0)
    up: tuple[float, float, float] = (1.0, 0.0, 0.0)
    width: int = 640
    height: int = 480
    fovy_deg: float = 50.0

    @property
    def K(self) -> np.ndarray:
        """(3, 3) OpenCV intrinsics."""
        return intrinsics(self.width, self.height, self.fovy_deg)

    @property
    def T_world_camera(self) -> np.ndarray:
        """(4, 4) camera pose, OpenCV axes (x right, y down, z forward)."""
        return look_at(self.eye, self.target, self.up)


@dataclass(frozen=True)
class Scene:
    """A table scene: objects, table, camera and an optional robot (see the module docstring)."""

    objects: tuple[ObjectPlacement, ...] = ()
    table: Table = field(default_factory=Table)
    camera: Camera = field(default_factory=Camera)
    robot: RobotMount = RobotMount.NONE
    robot_pose: tuple | None = None  # ((x, y, z), (w, x, y, z)); None = default of the mount
    timestep: float = 0.002

    def __post_init__(self):
        object.__setattr__(self, "objects", tuple(self.objects))
        object.__setattr__(self, "robot", RobotMount(self.robot))


def _default_catalog(name: str, color: str | None):
    from edgs_jax import objects  # imported lazily: the object set is a separate package

    return objects.get(name, color=color)


def _quat_of_mat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def _scaled_inertia(mesh, mass: float) -> np.ndarray:
    """(6,) full inertia [ixx, iyy, izz, ixy, ixz, iyz] about the origin for ``mass`` kg."""
    if mesh.is_watertight and mesh.volume > 1e-9:
        I = np.asarray(mesh.moment_inertia) * (mass / mesh.mass)
    else:  # solid box of the extents
        ex = mesh.extents
        I = np.diag(mass / 12.0 * (ex[[1, 0, 0]] ** 2 + ex[[2, 2, 1]] ** 2))
    floor = 1e-7 * max(mass, 1e-3)
    I = I + np.eye(3) * floor
    return np.array([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])


def _add_mesh(spec: mujoco.MjSpec, name: str, mesh) -> str:
    spec.add_mesh(name=name, uservert=np.asarray(mesh.vertices, float).ravel().tolist(),
                  userface=np.asarray(mesh.faces, int).ravel().tolist())
    return name


def _add_object(spec, k: int, placement: ObjectPlacement, obj, mesh_names: dict) -> None:
    key = placement.name
    if key not in mesh_names:
        tag = f"{len(mesh_names)}"
        vis = _add_mesh(spec, f"mesh{tag}_visual", obj.mesh)
        parts = [_add_mesh(spec, f"mesh{tag}_part{j}", p) for j, p in enumerate(obj.parts)]
        mesh_names[key] = (vis, parts)
    vis, parts = mesh_names[key]
    material = str(getattr(obj, "material", "")).lower()
    spec_s, shin = next((v for m, v in _MATERIAL_LOOK.items() if m in material), _DEFAULT_LOOK)
    mat = spec.add_material(name=f"obj{k}_material", specular=spec_s, shininess=shin, rgba=[1, 1, 1, 1])
    body = spec.worldbody.add_body(name=f"obj{k}", pos=list(placement.pos), quat=list(placement.quat))
    body.add_freejoint(name=f"obj{k}_free")
    body.explicitinertial = True
    body.mass = float(obj.mass)
    body.ipos = [0.0, 0.0, 0.0]
    body.fullinertia = _scaled_inertia(obj.mesh, float(obj.mass)).tolist()
    rgba = [float(c) for c in obj.rgba]
    body.add_geom(name=f"obj{k}_visual", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=vis, rgba=rgba,
                  material=mat.name, contype=0, conaffinity=0, group=VISUAL_GROUP)
    for j, part in enumerate(parts):
        body.add_geom(name=f"obj{k}_part{j}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=part, rgba=rgba,
                      contype=1, conaffinity=1, group=COLLISION_GROUP, priority=1, condim=4,
                      friction=[float(obj.mu), TORSIONAL_FRICTION, 1e-4])


def _add_stage(spec: mujoco.MjSpec, scene: Scene) -> None:
    t = scene.table
    spec.option.timestep = scene.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.visual.headlight.ambient = [0.35] * 3
    spec.visual.headlight.diffuse = [0.25] * 3
    spec.visual.headlight.specular = [0.05] * 3
    spec.visual.global_.offwidth = max(640, scene.camera.width)
    spec.visual.global_.offheight = max(480, scene.camera.height)
    spec.worldbody.add_light(name="top", pos=[0.0, 0.0, 1.5], dir=[0.15, 0.1, -1.0], castshadow=False,
                             type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, diffuse=[0.55] * 3, specular=[0.2] * 3)
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1],
                            pos=[0, 0, -t.height], rgba=[0.3, 0.3, 0.32, 1])
    spec.worldbody.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, rgba=list(t.rgba),
                            size=[t.size[0] / 2, t.size[1] / 2, t.thickness / 2], pos=[0, 0, -t.thickness / 2],
                            friction=[t.mu, TORSIONAL_FRICTION, 1e-4])
    cam = scene.camera
    R_world_mj = cam.T_world_camera[:3, :3] @ MUJOCO_TO_OPENCV
    spec.worldbody.add_camera(name=CAMERA_NAME, pos=list(cam.eye), quat=_quat_of_mat(R_world_mj).tolist(),
                              fovy=cam.fovy_deg)


def _robot_file(mount: RobotMount) -> Path:
    import edgs_jax.models

    name = {RobotMount.HAND: "inspire_right.xml", RobotMount.UR5_HAND: "ur5_inspire.xml"}[mount]
    path = Path(edgs_jax.models.__file__).parent / name
    if not path.is_file():
        raise ModelError(f"robot model {name} is missing from edgs_jax/models; RobotMount.NONE needs no robot")
    return path


def _add_robot(spec: mujoco.MjSpec, scene: Scene) -> None:
    if scene.robot == RobotMount.NONE:
        return
    pos, quat = scene.robot_pose or (HAND_POSE if scene.robot == RobotMount.HAND else UR5_BASE_POSE)
    child = mujoco.MjSpec.from_file(str(_robot_file(scene.robot)))
    for name in _ROBOT_OPTIONS:  # the robot model's contact settings govern the whole scene
        setattr(spec.option, name, getattr(child.option, name))
    frame = spec.worldbody.add_frame(pos=list(pos), quat=list(quat))
    spec.attach(child, frame=frame, prefix=ROBOT_PREFIX)


@dataclass(eq=False)
class BuiltScene:
    """A compiled scene: MuJoCo model and data plus the instance bookkeeping.

    object_body: (n,) body id of each placement. object_qpos: (n,) qpos
    address of each free joint. geom_instance: (ngeom,) instance id of every
    geom (k + 1 for placement k, 0 otherwise). geom_robot: (ngeom,) bool, the
    geoms of the robot's own bodies (names under ``ROBOT_PREFIX``).
    """

    scene: Scene
    model: mujoco.MjModel
    data: mujoco.MjData
    object_body: np.ndarray
    object_qpos: np.ndarray
    geom_instance: np.ndarray
    objects: list
    geom_robot: np.ndarray

    @property
    def instance_names(self) -> dict[int, str]:
        """Instance id -> object name."""
        return {k + 1: p.name for k, p in enumerate(self.scene.objects)}

    def reset(self) -> None:
        """Robot at its reference configuration, objects at their placements; forward kinematics."""
        mujoco.mj_resetData(self.model, self.data)
        for adr, p in zip(self.object_qpos, self.scene.objects):
            self.data.qpos[adr:adr + 7] = [*p.pos, *p.quat]
        mujoco.mj_forward(self.model, self.data)

    def object_poses(self) -> np.ndarray:
        """(n, 7) current [x, y, z, qw, qx, qy, qz] of every object."""
        return np.array([self.data.qpos[a:a + 7] for a in self.object_qpos]).reshape(-1, 7)

    def set_object_poses(self, poses) -> None:
        """Places every object at ``poses`` (n, 7) [x, y, z, qw, qx, qy, qz], zero velocity; forward kinematics."""
        poses = np.asarray(poses, dtype=float).reshape(-1, 7)
        if len(poses) != len(self.object_qpos):
            raise InputError(f"need {len(self.object_qpos)} object poses (n, 7), got {len(poses)}")
        for adr, q in zip(self.object_qpos, poses):
            self.data.qpos[adr:adr + 7] = q
        for b in self.object_body:
            dof = self.model.jnt_dofadr[self.model.body_jntadr[b]]
            self.data.qvel[dof:dof + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def settle(self, duration: float = 0.6, max_duration: float = MAX_SETTLE) -> Scene:
        """Simulates ``duration`` s under gravity, then on in steps of ``REST_WINDOW`` s while an object
        still moves (:meth:`moving`), up to ``max_duration`` s in all; returns the scene with the
        objects' resting poses. A scene at rest after ``duration`` is returned as it is then.

        Measured on the application experiment's scenes (seeds 0-1): after 0.6 s, 58 of 80 held a
        round or lying fruit or vegetable still rolling or rocking at 1-17 mm/s (plum, cucumber,
        lemon, carrot, corn); the robot's scene, built from those poses with the velocities dropped,
        saw them creep 3-9 mm within its first second, under the planning image.
        """
        if not (duration >= 0 and max_duration >= 0):
            raise InputError(f"settle durations must be >= 0 s, got {duration} and {max_duration}")
        dt = self.model.opt.timestep
        done, most, window = (int(round(t / dt)) for t in (duration, max_duration, REST_WINDOW))
        self.advance(done)
        while done < most and self.moving():
            steps = min(window, most - done)
            self.advance(steps)
            done += steps
        return self.current_scene()

    def moving(self) -> bool:
        """Whether an object moves faster than ``REST_SPEED`` m/s or turns faster than ``REST_SPIN`` rad/s."""
        speed, spin = self.object_speeds()
        return bool(np.any(speed > REST_SPEED) or np.any(spin > REST_SPIN))

    def advance(self, steps: int) -> None:
        """Advances the physics ``steps`` time steps (``model.opt.timestep`` each), then forward kinematics."""
        for _ in range(steps):
            mujoco.mj_step(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)

    def current_scene(self) -> Scene:
        """The scene with every object placed where it is now."""
        placements = tuple(
            replace(p, pos=tuple(map(float, q[:3])), quat=tuple(map(float, q[3:] / np.linalg.norm(q[3:]))))
            for p, q in zip(self.scene.objects, self.object_poses()))
        return replace(self.scene, objects=placements)

    def catalog(self) -> Catalog:
        """The catalog of this build: each placement's (name, colour) -> the object model it was built with."""
        models = {(p.name, p.color): o for p, o in zip(self.scene.objects, self.objects)}

        def get(name: str, color: str | None):
            if (name, color) not in models:
                raise InputError(f"this scene has no {name!r} in colour {color!r}")
            return models[(name, color)]

        return get

    def object_speeds(self) -> tuple[np.ndarray, np.ndarray]:
        """(n,) linear speed (m/s) and (n,) angular speed (rad/s) of every object body now."""
        dofs = [self.model.jnt_dofadr[self.model.body_jntadr[b]] for b in self.object_body]
        v = np.array([self.data.qvel[d:d + 6] for d in dofs]).reshape(-1, 6)
        return np.linalg.norm(v[:, :3], axis=1), np.linalg.norm(v[:, 3:], axis=1)

    def max_object_speed(self) -> float:
        """Largest linear speed (m/s) of any object body now (0 without objects)."""
        speed, _ = self.object_speeds()
        return float(speed.max()) if len(speed) else 0.0


def build_scene(scene: Scene, catalog: Catalog | None = None) -> BuiltScene:
    """Compiles ``scene`` into a MuJoCo model; objects come from ``catalog`` (default ``edgs_jax.objects.get``)."""
    catalog = catalog or _default_catalog
    spec = mujoco.MjSpec()
    spec.modelname = "edgs_table_scene"
    _add_stage(spec, scene)
    objs, mesh_names = [], {}
    for k, placement in enumerate(scene.objects):
        obj = catalog(placement.name, placement.color)
        objs.append(obj)
        _add_object(spec, k, placement, obj, mesh_names)
    _add_robot(spec, scene)
    try:
        model = spec.compile()
    except ValueError as err:
        raise ModelError(f"the scene does not compile: {err}") from err
    data = mujoco.MjData(model)
    bodies = np.array([model.body(f"obj{k}").id for k in range(len(objs))], dtype=int)
    qpos = np.array([model.jnt_qposadr[model.body_jntadr[b]] for b in bodies], dtype=int)
    geom_instance = np.zeros(model.ngeom, dtype=np.int32)
    for k, b in enumerate(bodies):
        geom_instance[model.geom_bodyid == b] = k + 1
    robot_body = np.array([model.body(b).name.startswith(ROBOT_PREFIX) for b in range(model.nbody)])
    built = BuiltScene(scene, model, data, bodies, qpos, geom_instance, objs, robot_body[model.geom_bodyid])
    built.reset()
    return built


# ----------------------------------------------------------------------------- sampling


def _footprint(mesh, yaw: float) -> np.ndarray:
    """(m, 2) convex footprint polygon (counter-clockwise) of an upright mesh turned by ``yaw``."""
    from scipy.spatial import ConvexHull

    xy = np.asarray(mesh.vertices)[:, :2]
    hull = xy[ConvexHull(xy).vertices]
    c, s = np.cos(yaw), np.sin(yaw)
    return hull @ np.array([[c, s], [-s, c]])


def _separated(a: np.ndarray, b: np.ndarray, gap: float) -> bool:
    """True when convex polygons a, b are at least ``gap`` apart along some edge normal (SAT)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12
        pa, pb = a @ normals.T, b @ normals.T
        if np.any((pb.min(0) - pa.max(0) >= gap) | (pa.min(0) - pb.max(0) >= gap)):
            return True
    return False


def place_objects(rng: np.random.Generator, items: Sequence[tuple[str, str | None]],
                  region=((-0.22, 0.26), (-0.30, 0.30)), gap: float = 0.01, max_tries: int = 300,
                  catalog: Catalog | None = None, drop: float = DROP_HEIGHT) -> tuple[ObjectPlacement, ...]:
    """Non-overlapping upright placements (random yaw) of ``items`` (name, colour) inside ``region``.

    region: ((x_min, x_max), (y_min, y_max)) metres on the table top; every
    footprint lies inside it and at least ``gap`` metres from the others.
    Objects start ``drop`` metres above resting on z = 0 (default
    ``DROP_HEIGHT``); settle them with ``settle_scene``.
    """
    catalog = catalog or _default_catalog
    (x0, x1), (y0, y1) = region
    placed, polys = [], []
    for name, color in items:
        obj = catalog(name, color)
        z = -float(np.asarray(obj.mesh.vertices)[:, 2].min()) + drop
        for _ in range(max_tries):
            yaw = rng.uniform(-np.pi, np.pi)
            poly = _footprint(obj.mesh, yaw)
            lo, hi = poly.min(0), poly.max(0)
            if hi[0] - lo[0] > x1 - x0 or hi[1] - lo[1] > y1 - y0:
                raise InputError(f"{name} ({hi - lo} m) does not fit in region {region}")
            xy = rng.uniform([x0 - lo[0], y0 - lo[1]], [x1 - hi[0], y1 - hi[1]])
            if all(_separated(poly + xy, q, gap) for q in polys):
                break
        else:
            raise InputError(f"could not place {name} after {max_tries} tries ({len(placed)} placed); "
                             "use fewer objects, a smaller gap or a larger region")
        polys.append(poly + xy)
        quat = (float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2)))
        placed.append(ObjectPlacement(name, (float(xy[0]), float(xy[1]), z), quat, color))
    return tuple(placed)


def settle_scene(scene: Scene, duration: float = 0.6, catalog: Catalog | None = None,
                 max_duration: float = MAX_SETTLE) -> Scene:
    """The scene after ``duration`` s of physics, and on while an object still moves (up to
    ``max_duration`` s; ``BuiltScene.settle``): objects at rest on the table.

    Raises InputError when an object left the table top (fell or was pushed off).
    """
    built = build_scene(scene, catalog)
    settled = built.settle(duration, max_duration)
    half = np.asarray(scene.table.size) / 2
    for p in settled.objects:
        if p.pos[2] < 0 or np.any(np.abs(p.pos[:2]) > half):
            raise InputError(f"{p.name} left the table while settling (now at {np.round(p.pos, 3)})")
    return settled


def sample_cluttered_scene(rng: np.random.Generator, n_objects: int, names: Sequence[str] | None = None,
                           colors: dict[str, Sequence[str | None]] | None = None, catalog: Catalog | None = None,
                           settle: float = 0.6, **place_kwargs) -> Scene:
    """A random settled scene of ``n_objects`` distinct-name objects drawn from ``names``.

    names: candidate object names (default ``edgs_jax.objects.names()``).
    colors: optional name -> colour variants to draw from (None = default colour).
    Extra keyword arguments go to ``place_objects`` (region, gap, max_tries).
    """
    if names is None:
        from edgs_jax import objects

        names = objects.names()
    if not 0 < n_objects <= len(names):
        raise InputError(f"n_objects must be in 1..{len(names)} (distinct names), got {n_objects}")
    chosen = rng.choice(len(names), size=n_objects, replace=False)
    items = []
    for i in chosen:
        options = list((colors or {}).get(names[i], [None]))
        items.append((names[i], options[rng.integers(len(options))]))
    scene = Scene(objects=place_objects(rng, items, catalog=catalog, **place_kwargs))
    return settle_scene(scene, settle, catalog) if settle > 0 else scene


# ----------------------------------------------------------------------------- rendering


class SceneRenderer:
    """Observations of a built scene from its ``overhead`` camera.

    backend: "gl" (``mujoco.Renderer``; needs a GL context, e.g. MUJOCO_GL=egl),
    "raycast" (``mj_multiRay``: exact depth and ids, flat Lambert colours), or
    "auto" (GL if a context can be made, else ray casting). Close it (or use
    ``with``) to release the GL context.
    """

    def __init__(self, built: BuiltScene, backend: str = "auto"):
        if backend not in ("auto", "gl", "raycast"):
            raise InputError(f"backend must be 'auto', 'gl' or 'raycast', got {backend!r}")
        self.built = built
        cam = built.scene.camera
        self.K, self.T_world_camera = cam.K, cam.T_world_camera
        self._gl = None
        if backend != "raycast":
            try:
                self._gl = mujoco.Renderer(built.model, height=cam.height, width=cam.width)
            except Exception as err:  # no display / EGL / OSMesa: any GL failure
                if backend == "gl":
                    raise ModelError(f"no GL context for rendering ({err}); set MUJOCO_GL=egl "
                                     "or use backend='raycast'") from err
        self.backend = "gl" if self._gl is not None else "raycast"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        """Releases the GL context (safe to call twice)."""
        if self._gl is not None:
            self._gl.close()
            self._gl = None

    def observe(self, segmentation: bool = True) -> Observation:
        """RGB, depth (metres along camera z, 0 = no return), if asked the ground-truth instance ids, and
        the robot's own pixels (``robot_mask``; None without a robot in the scene)."""
        has_robot = bool(self.built.geom_robot.any())
        rgb, depth, ids, robot = (self._render_gl(segmentation or has_robot) if self._gl is not None
                                  else self._render_rays())
        return Observation(rgb=rgb, depth=depth, K=self.K, T_world_camera=self.T_world_camera,
                           segmentation=ids if segmentation else None, instance_names=self.built.instance_names,
                           robot_mask=robot if has_robot else None)

    def _render_gl(self, ids: bool):
        m, d, r = self.built.model, self.built.data, self._gl
        r.update_scene(d, camera=CAMERA_NAME)
        rgb = r.render().copy()
        r.enable_depth_rendering()
        r.update_scene(d, camera=CAMERA_NAME)
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        depth[depth >= 0.999 * m.vis.map.zfar * m.stat.extent] = 0.0
        if not ids:  # the segmentation pass gives the instance ids and the robot's own pixels
            return rgb, depth, None, None
        r.enable_segmentation_rendering()
        r.update_scene(d, camera=CAMERA_NAME)
        seg = r.render()
        r.disable_segmentation_rendering()
        is_geom = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (seg[..., 0] >= 0)
        geom = np.where(is_geom, seg[..., 0], 0)  # ids of other object types (sites) are not geom ids
        instance = np.where(is_geom, self.built.geom_instance[geom], 0).astype(np.int32)
        return rgb, depth, instance, is_geom & self.built.geom_robot[geom]

    def _render_rays(self):
        m, d = self.built.model, self.built.data
        cam = self.built.scene.camera
        R = self.T_world_camera[:3, :3]
        rays_cam = pixel_rays(self.K, cam.width, cam.height).reshape(-1, 3)
        unit_cam = rays_cam / np.linalg.norm(rays_cam, axis=1, keepdims=True)
        vec = np.ascontiguousarray(unit_cam @ R.T)
        n = len(vec)
        geomid = np.full(n, -1, dtype=np.int32)
        dist = np.full(n, -1.0)
        normal = np.zeros((n, 3))
        groups = np.array([1 if g <= VISUAL_GROUP else 0 for g in range(6)], dtype=np.uint8)
        mujoco.mj_multiRay(m, d, np.asarray(cam.eye, float), vec.ravel(), groups, 1, -1, geomid, dist,
                           normal.reshape(-1), n, 1e3)
        hit = geomid >= 0
        depth = np.where(hit, dist * unit_cam[:, 2], 0.0).astype(np.float32)
        ids = np.where(hit, self.built.geom_instance[np.clip(geomid, 0, None)], 0).astype(np.int32)
        robot = hit & self.built.geom_robot[np.clip(geomid, 0, None)]
        rgb = self._lambert(geomid, normal, vec, hit)
        shape = (cam.height, cam.width)
        return rgb.reshape(*shape, 3), depth.reshape(shape), ids.reshape(shape), robot.reshape(shape)

    def _lambert(self, geomid, normal, view, hit) -> np.ndarray:
        m = self.built.model
        base = m.geom_rgba[np.clip(geomid, 0, None), :3]
        n = normal * np.where(np.sum(normal * view, axis=1, keepdims=True) > 0, -1.0, 1.0)
        light = m.vis.headlight.ambient[0] + m.vis.headlight.diffuse[0] * np.clip(-np.sum(n * view, axis=1), 0, 1)
        for j in range(m.nlight):
            ldir = m.light_dir[j] / np.linalg.norm(m.light_dir[j])
            light = light + m.light_diffuse[j, 0] * np.clip(-(n @ ldir), 0, 1) + m.light_ambient[j, 0]
        rgb = np.clip(base * light[:, None], 0, 1)
        rgb[~hit] = 0.0
        return (rgb * 255 + 0.5).astype(np.uint8)


def render_observation(scene: Scene | BuiltScene, backend: str = "auto", catalog: Catalog | None = None,
                       segmentation: bool = True) -> Observation:
    """One observation of ``scene`` (built if needed) from its camera; the renderer is closed afterwards."""
    built = scene if isinstance(scene, BuiltScene) else build_scene(scene, catalog)
    with SceneRenderer(built, backend) as renderer:
        return renderer.observe(segmentation)
