"""Finger closing against MuJoCo C's collision distances (mj_geomDistance between the hand
MJCF's capsules/boxes and a primitive geom), analytic signed distances of the primitives,
and NumPy re-computations of the intersection descriptors.

The kernel runs in float32 (the planner's dtype) through one batched jitted function with a
fixed batch size (one compile); the references run in float64."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from edgs_jax import kernels as K
from edgs_jax import robots
from edgs_kernels.sdf import SDFField

NODES = 44  # analytic fields: NODES^3 grid (one shape for every primitive: one compile)
VOXEL = 0.003  # m
SURFACE_TOL = 1e-3  # m, |analytic sdf| of a contact point
STOP_TOL = 5e-4  # m, MuJoCo distance of a touching finger at the returned h is below this ...
PENETRATION_TOL = 1e-3  # m, ... and above minus this (no penetration over 1 mm)
BACKOFF = 0.02  # h, the touching finger opened by this is clear of the object (MuJoCo distance > 0)
MATCH_TOL_SMOOTH = 1e-3  # m, contact vs MuJoCo's closest point on a sphere or cylinder
MATCH_TOL_BOX = 2.5e-3  # m, on a box (capsules lying along a face or edge touch along a line)
NORMAL_TOL_DEG = 10.0  # inward normal vs MuJoCo's closest-point direction (sphere, cylinder)
TABLE_TOL = 1e-6  # m, table depth (float32) vs MuJoCo's plane distance (both exact)
BOX_LATTICE_TOL = 1e-3  # m, palm-into-sphere depth (a few mm) from the 8 mm box lattice vs MuJoCo
FEATURE_TOL = 1e-6  # descriptors (float32) vs NumPy (float64) of the same contacts
SINGLE_TOL = 1e-6  # one-by-one vs batched (float32; XLA may fuse the two programs differently)
SEEDS = range(3)
H_PRE = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])  # open fingers, thumb swung in
DISTMAX = 0.05  # m, MuJoCo distance queries report up to this

hand = robots.inspire_hand()
points = K.hand_points(hand)
FINGER_GEOMS = [[g for g in range(hand.ngeom) if hand.body_names[hand.geom_bodyid[g]].startswith(f)]
                for f in ("little", "ring", "middle", "index", "thumb_p")]  # thumb_proximal's subtree below
FINGER_GEOMS[4] = [hand.geom_id(n) for n in ("thumb_proximal", "thumb_intermediate", "thumb_distal")]

# Primitive, size (MuJoCo's), pose in the hand frame: objects held between the fingers and the thumb.
ACROSS = Rotation.from_euler("x", 90.0, degrees=True)  # object z along the hand's y (across the fingers)
PRIMITIVES = {
    "sphere": ((0.03,), np.array([0.06, 0.0, 0.14]), Rotation.identity()),
    "cylinder": ((0.025, 0.06), np.array([0.055, 0.0, 0.14]), ACROSS),
    "box": ((0.018, 0.045, 0.022), np.array([0.05, 0.0, 0.155]), ACROSS),
}
MJ_GEOM = {"sphere": mujoco.mjtGeom.mjGEOM_SPHERE, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
           "box": mujoco.mjtGeom.mjGEOM_BOX}


def analytic_sdf(kind: str, size, p: np.ndarray) -> np.ndarray:
    """Exact signed distance (n,) of points p (n, 3) in the primitive's frame (MuJoCo's geom shapes)."""
    if kind == "sphere":
        return np.linalg.norm(p, axis=-1) - size[0]
    if kind == "cylinder":
        q = np.stack([np.linalg.norm(p[:, :2], axis=-1) - size[0], np.abs(p[:, 2]) - size[1]], axis=-1)
    else:
        q = np.abs(p) - np.asarray(size)
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def analytic_normal(case: dict, p: np.ndarray, step: float = 1e-7) -> np.ndarray:
    """Unit outward normal (3,) of the primitive at p (3,) (object frame), by central differences."""
    offsets = step * np.eye(3)
    kind, size = case["kind"], case["size"]
    gradient = analytic_sdf(kind, size, p + offsets) - analytic_sdf(kind, size, p - offsets)
    return gradient / np.linalg.norm(gradient)


def analytic_field(kind: str, size) -> SDFField:
    axis = VOXEL * (np.arange(NODES) - 0.5 * (NODES - 1))
    nodes = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    values = analytic_sdf(kind, size, nodes).reshape(NODES, NODES, NODES)
    return SDFField(jnp.full(3, axis[0], jnp.float32), jnp.asarray(VOXEL, jnp.float32),
                    jnp.asarray(values, jnp.float32))


def wxyz(rotation: Rotation) -> np.ndarray:
    return np.roll(rotation.as_quat(), 1)


def make_case(kind: str, seed: int, offset=np.zeros(3), wrist_z: float = 0.4) -> dict:
    """A random wrist pose in the world with the primitive placed in the hand (jittered by the seed)."""
    rng = np.random.default_rng(seed)
    size, pos_hand, rot_hand = PRIMITIVES[kind]
    R_wh = Rotation.random(random_state=seed)
    p_wh = np.array([0.1, -0.2, wrist_z]) + rng.uniform(-0.05, 0.05, 3)
    R_ho = rot_hand * Rotation.from_rotvec(rng.normal(size=3) * 0.1)
    p_ho = pos_hand + rng.uniform(-0.005, 0.005, 3) + offset
    return dict(kind=kind, size=size, wrist_pos=p_wh, wrist_rot=R_wh, obj_pos=p_wh + R_wh.apply(p_ho),
                obj_rot=R_wh * R_ho)


def stack_inputs(cases: list[dict], dtype=np.float64):
    fields = [analytic_field(c["kind"], c["size"]) for c in cases]
    scene = K.PlacedField(SDFField(*(jnp.stack(x) for x in zip(*fields))),
                          jnp.asarray(np.stack([c["obj_pos"] for c in cases]), dtype),
                          jnp.asarray(np.stack([wxyz(c["obj_rot"]) for c in cases]), dtype))
    wrist_pos = jnp.asarray(np.stack([c["wrist_pos"] for c in cases]), dtype)
    wrist_rot = jnp.asarray(np.stack([c["wrist_rot"].as_rotvec() for c in cases]), dtype)
    h_pre = jnp.asarray(np.tile(H_PRE, (len(cases), 1)), dtype)
    return scene, wrist_pos, wrist_rot, h_pre


_close_batch = jax.jit(jax.vmap(K.close_hand, in_axes=(None, None, 0, 0, 0, 0)))
_close_one = jax.jit(K.close_hand)
_forward_kinematics = jax.jit(K.forward_kinematics)


def close(cases) -> K.Closing:
    """Float32 closing of the cases (padded by repeats to BATCH, so every call shares one compile), as NumPy."""
    padded = (list(cases) * BATCH)[:BATCH]
    result = _close_batch(hand, points, *stack_inputs(padded, np.float32))
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[: len(cases)], result)


class MjScene:
    """The hand MJCF (root on a free joint) with the primitive as a static geom, and a table plane."""

    def __init__(self, case: dict):
        spec = mujoco.MjSpec.from_file(hand.mjcf_path)
        spec.body("hand").add_freejoint()
        body = spec.worldbody.add_body(name="object", pos=case["obj_pos"], quat=wxyz(case["obj_rot"]))
        size = list(case["size"]) + [0.0] * (3 - len(case["size"]))
        body.add_geom(name="object", type=MJ_GEOM[case["kind"]], size=size)
        spec.worldbody.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2.0, 2.0, 0.1])
        self.m = spec.compile()
        self.d = mujoco.MjData(self.m)
        self.d.qpos[:3], self.d.qpos[3:7] = case["wrist_pos"], wxyz(case["wrist_rot"])
        self.object, self.table = self.m.geom("object").id, self.m.geom("table").id

    def set_h(self, h):
        self.d.qpos[7:] = np.asarray(K.hand_qpos(hand, jnp.asarray(h, jnp.float64)))
        mujoco.mj_forward(self.m, self.d)

    def distance(self, h, geoms, to=None):
        """Least MuJoCo distance (m) between the hand geoms and the object (or ``to``), and the
        (object point, hand point) of that pair."""
        self.set_h(h)
        best, fromto = DISTMAX, np.full(6, np.nan)
        for g in geoms:  # hand geom ids, by name in this model (the table comes first here)
            ft = np.zeros(6)
            other = self.m.geom(hand.geom_names[g]).id
            dist = mujoco.mj_geomDistance(self.m, self.d, self.object if to is None else to, other, DISTMAX, ft)
            if dist < best:
                best, fromto = dist, ft
        return best, fromto[:3], fromto[3:]


CASES = [make_case(kind, seed) for kind in PRIMITIVES for seed in SEEDS]
BATCH = len(CASES)


@pytest.fixture(scope="module")
def results():
    return close(CASES)


def take(result, i):
    return jax.tree_util.tree_map(lambda x: x[i], result)


def test_hand_points_lie_on_their_geoms_in_mujoco():
    """Capsule points on the geom axis within the half-length, box points on the box surface, in
    MuJoCo's geom frames; each point moves with exactly its group's actuator."""
    m = mujoco.MjModel.from_xml_path(hand.mjcf_path)
    d = mujoco.MjData(m)
    h = np.random.default_rng(0).uniform(0.0, 1.0, hand.nu)
    d.qpos[:] = np.asarray(K.hand_qpos(hand, jnp.asarray(h)))
    mujoco.mj_kinematics(m, d)
    xpos, xquat = _forward_kinematics(hand, jnp.asarray(d.qpos))
    world = np.asarray(K.points_in_hand(points, xpos, xquat, np.arange(len(points.body))))
    geom = np.asarray(points.geom)
    local = np.einsum("nji,nj->ni", d.geom_xmat[geom].reshape(-1, 3, 3), world - d.geom_xpos[geom])
    size, capsule = m.geom_size[geom], np.asarray(points.radius) > 0.0
    assert np.abs(local[capsule, :2]).max() < 1e-12
    assert np.all(np.abs(local[capsule, 2]) <= size[capsule, 1] + 1e-12)
    scaled = np.abs(local[~capsule]) / size[~capsule]
    assert np.abs(scaled.max(axis=1) - 1.0).max() < 1e-9 and scaled.max() <= 1.0 + 1e-9
    np.testing.assert_allclose(np.asarray(points.radius)[capsule], size[capsule, 0])
    base = world
    for a in range(hand.nu):
        moved_h = h.copy()
        moved_h[a] = 1.0 - h[a]
        xpos, xquat = _forward_kinematics(hand, K.hand_qpos(hand, jnp.asarray(moved_h)))
        moved = np.asarray(K.points_in_hand(points, xpos, xquat, np.arange(len(points.body))))
        moves = np.linalg.norm(moved - base, axis=1) > 1e-9
        group = [a, hand.actuator_id("thumb_bend")] if a == hand.actuator_id("thumb_rotation") else [a]
        in_group = np.isin(points.group, group)  # the thumb rotation also swings the bend links
        assert np.all(moves <= in_group) and moves[in_group].mean() > 0.9  # (points on a joint axis stay)


@pytest.mark.parametrize("i", range(len(CASES)))
def test_closing_stops_at_first_contact_on_the_surface(results, i):
    case, r = CASES[i], take(results, i)
    mj = MjScene(case)
    smooth = case["kind"] != "box"
    assert r.contact_active.sum() >= 4 and not r.starts_inside
    assert r.penetration_object < PENETRATION_TOL and r.penetration_table == 0.0
    p_object = case["obj_rot"].inv().apply(r.contact_pos - case["obj_pos"])
    for f, geoms in enumerate(FINGER_GEOMS):
        actuator = points.closing[f]
        distance, on_object, _ = mj.distance(r.h, geoms)
        if not r.contact_active[f]:  # closed fully without touching
            assert r.h[actuator] == 1.0 and distance > 0.0
            continue
        assert abs(analytic_sdf(case["kind"], case["size"], p_object[f:f + 1])[0]) < SURFACE_TOL
        assert -PENETRATION_TOL < distance < STOP_TOL, (f, distance)
        opened = r.h.copy()
        opened[actuator] -= BACKOFF
        if opened[actuator] >= H_PRE[actuator]:
            assert mj.distance(opened, geoms)[0] > 0.0
        match = MATCH_TOL_SMOOTH if smooth else MATCH_TOL_BOX
        assert np.linalg.norm(r.contact_pos[f] - on_object) < match, (f, np.linalg.norm(r.contact_pos[f] - on_object))
        if smooth:  # the primitive's exact inward normal at MuJoCo's closest point
            local = case["obj_rot"].inv().apply(on_object - case["obj_pos"])
            inward = -case["obj_rot"].apply(analytic_normal(case, local))
            angle = np.degrees(np.arccos(np.clip(inward @ r.contact_normal[f], -1.0, 1.0)))
            assert angle < NORMAL_TOL_DEG
        assert r.contact_geom[f] in geoms
    np.testing.assert_allclose(np.linalg.norm(r.contact_normal, axis=1), 1.0, atol=FEATURE_TOL)


def test_finger_with_nothing_in_its_path_closes_fully():
    """A small sphere in front of the index finger only: the little and ring fingers close to 1, inactive."""
    case = make_case("sphere", 7)
    case["size"] = (0.012,)
    R_wh = case["wrist_rot"]
    case["obj_pos"] = case["wrist_pos"] + R_wh.apply([0.035, 0.03, 0.19])
    r = take(close([case]), 0)
    mj = MjScene(case)
    assert r.contact_active[3]  # the index finger touches
    for f in (0, 1):
        assert not r.contact_active[f] and r.h[points.closing[f]] == 1.0
        assert mj.distance(r.h, FINGER_GEOMS[f])[0] > 0.0


def test_batched_equals_one_by_one(results):
    for i in (0, 4, 8):
        single = _close_one(hand, points, *(jax.tree_util.tree_map(lambda x: x[0], a)
                                            for a in stack_inputs([CASES[i]], np.float32)))
        for name, value in single._asdict().items():
            np.testing.assert_allclose(np.asarray(value), getattr(results, name)[i], atol=SINGLE_TOL, err_msg=name)


def test_start_inside_the_object_is_flagged():
    """A sphere pushed into the palm: flagged, with MuJoCo's depth (palm boxes sampled on a lattice)."""
    case = make_case("sphere", 11, offset=np.array([-0.015, 0.0, -0.06]))
    r = take(close([case]), 0)
    depth = -MjScene(case).distance(H_PRE, range(hand.ngeom))[0]
    assert depth > 0.003 and r.starts_inside
    assert abs(r.initial_penetration - depth) < BOX_LATTICE_TOL
    assert r.penetration_object >= r.initial_penetration - 1e-12  # the palm stays inside


def test_table_penetration_matches_mujoco():
    """Fingers pointing down with the wrist 0.12 m above the table: the exact depth of the lowest geom."""
    case = make_case("sphere", 12)
    case["wrist_rot"] = Rotation.from_euler("y", 180.0, degrees=True) * Rotation.from_euler("z", 30.0, degrees=True)
    case["wrist_pos"] = np.array([0.0, 0.0, 0.12])
    case["obj_pos"] = np.array([0.5, 0.5, 0.5])  # out of reach
    high = dict(case, wrist_pos=np.array([0.0, 0.0, 0.5]))
    r = close([case, high])
    mj = MjScene(case)
    depth = -mj.distance(r.h[0], range(hand.ngeom), to=mj.table)[0]
    assert depth > 0.02
    assert abs(r.penetration_table[0] - depth) < TABLE_TOL
    assert r.penetration_table[1] == 0.0 and not r.contact_active.any()


_close_table_stop = jax.jit(jax.vmap(lambda *a: K.close_hand(*a[:-1], table_stop=True, table_depth=a[-1]),
                                     in_axes=(None, None, 0, 0, 0, 0, None)))


@pytest.mark.parametrize("depth", [0.0, 0.003])
def test_table_stop_fingers_stall_on_the_table_as_in_mujoco(depth):
    """Palm down 5 cm above the table, nothing to grasp: with ``table_stop`` the four fingers stop where
    MuJoCo puts them ``depth`` into the table plane, inactive, instead of curling through it; the thumb,
    under the table from its pre-shape on, closes as before and its depth is reported the same."""
    case = make_case("sphere", 12)
    case["wrist_rot"] = Rotation.from_euler("y", 90.0, degrees=True)  # palm (hand x) faces down
    case["wrist_pos"] = np.array([0.0, 0.0, 0.05])
    case["obj_pos"] = np.array([0.5, 0.5, 0.5])  # out of reach
    plain = take(close([case]), 0)
    padded = ([case] * BATCH)[:BATCH]
    stop = take(jax.tree_util.tree_map(np.asarray, _close_table_stop(hand, points, *stack_inputs(padded, np.float32),
                                                                      jnp.float32(depth))), 0)
    mj = MjScene(case)
    assert not plain.contact_active.any() and not stop.contact_active.any()
    for f in range(4):
        c = points.closing[f]
        assert plain.h[c] == 1.0 and 0.0 < stop.h[c] < 0.5
        gap = mj.distance(stop.h, FINGER_GEOMS[f], to=mj.table)[0]
        assert -depth - TABLE_TOL < gap < -depth + STOP_TOL
    thumb = points.closing[4]
    assert stop.h[thumb] == plain.h[thumb] == 1.0
    assert mj.distance(H_PRE, FINGER_GEOMS[4], to=mj.table)[0] < 0.0  # under the table at the pre-shape
    assert stop.penetration_table == pytest.approx(plain.penetration_table, abs=TABLE_TOL)
    assert plain.penetration_table > 0.003


def test_table_stop_thumb_rising_out_of_the_table_onto_the_object():
    """Palm down 8 cm above the table, the opposed thumb 3.4 cm under it at the pre-shape and rising as it
    closes, onto a small sphere just above the table: with ``table_stop`` it touches the sphere where it
    does without (MuJoCo's distance), also on a 3-value grid, whose one step takes the thumb out of the
    table and onto the sphere (the table there is its way out, not a stop)."""
    case = make_case("sphere", 12)
    case["wrist_rot"] = Rotation.from_euler("y", 90.0, degrees=True)
    case["wrist_pos"] = np.array([0.0, 0.0, 0.08])
    case["size"], case["obj_rot"] = (0.006,), Rotation.identity()
    case["obj_pos"] = np.array([0.155, 0.019, 0.013])
    thumb = points.closing[4]
    mj = MjScene(case)
    assert mj.distance(H_PRE, FINGER_GEOMS[4], to=mj.table)[0] < -0.03
    padded = stack_inputs(([case] * BATCH)[:BATCH], np.float32)
    for steps in (3, 32):
        closed = {}
        for stop in (False, True):
            fn = jax.jit(jax.vmap(lambda *a, s=stop, n=steps: K.close_hand(*a, steps=n, refine=8, table_stop=s,
                                                                            table_depth=0.003),
                                  in_axes=(None, None, 0, 0, 0, 0)))
            closed[stop] = take(jax.tree_util.tree_map(np.asarray, fn(hand, points, *padded)), 0)
        for r in closed.values():
            assert r.contact_active[4]
            assert -PENETRATION_TOL < mj.distance(r.h, FINGER_GEOMS[4])[0] < STOP_TOL
            assert mj.distance(r.h, FINGER_GEOMS[4], to=mj.table)[0] > -0.003
        assert abs(closed[True].h[thumb] - closed[False].h[thumb]) < 1e-3


def test_dtype_follows_input_and_no_retrace(results):
    assert results.h.dtype == results.contact_pos.dtype == np.float32
    shapes = jax.eval_shape(lambda *a: _close_batch(hand, points, *a), *stack_inputs(CASES, np.float64))
    assert shapes.h.dtype == shapes.contact_pos.dtype == shapes.penetration_table.dtype == jnp.float64
    before = _close_batch._cache_size()
    moved = [dict(c, wrist_pos=c["wrist_pos"] + 0.001, obj_pos=c["obj_pos"] + 0.001) for c in CASES]
    close(moved[::-1])  # new poses and fields, same shapes
    assert _close_batch._cache_size() == before


def test_intersection_features_match_numpy(results):
    center = np.stack([c["obj_pos"] for c in CASES])
    features = jax.tree_util.tree_map(np.asarray, jax.jit(jax.vmap(K.intersection_features))(
        jax.tree_util.tree_map(jnp.asarray, results), jnp.asarray(center, jnp.float32)))
    for i in range(len(CASES)):
        r = take(results, i)
        on = np.nonzero(r.contact_active)[0]
        c, n = r.contact_pos[on], r.contact_normal[on]
        assert features.n_active[i] == len(on)
        fingers = [j for j in on if j != 4]
        opposition = max([max(0.0, -n_f @ r.contact_normal[4]) for n_f in r.contact_normal[fingers]] + [0.0])
        assert features.opposition[i] == pytest.approx(opposition * r.contact_active[4], abs=FEATURE_TOL)
        assert features.normal_balance[i] == pytest.approx(1.0 - np.linalg.norm(n.sum(0)) / len(on), abs=FEATURE_TOL)
        spread = max(np.linalg.norm(a - b) for a in c for b in c)
        assert features.spread[i] == pytest.approx(spread, abs=FEATURE_TOL)
        assert features.centroid_offset[i] == pytest.approx(np.linalg.norm(c.mean(0) - center[i]), abs=FEATURE_TOL)
        assert features.valid[i]


def test_thumb_contact_curve_is_on_the_surface():
    case = CASES[0]
    scene, wrist_pos, wrist_rot, h_pre = (jax.tree_util.tree_map(lambda x: x[0], a)
                                          for a in stack_inputs([case], np.float32))
    rotations = jnp.linspace(0.7, 1.0, 4)
    curve = jax.tree_util.tree_map(np.asarray, jax.jit(K.thumb_contact_curve, static_argnums=(7, 8))(
        hand, points, scene, wrist_pos, wrist_rot, h_pre, rotations, hand.actuator_id("thumb_rotation"),
        hand.actuator_id("thumb_bend")))
    assert curve.active.all()
    local = case["obj_rot"].inv().apply(curve.contact_pos - case["obj_pos"])
    assert np.abs(analytic_sdf("sphere", case["size"], local)).max() < SURFACE_TOL
    assert np.linalg.norm(np.diff(curve.contact_pos, axis=0), axis=1).min() > 1e-3  # a curve, not a point
    mj = MjScene(case)
    for k, rotation in enumerate(np.asarray(rotations)):
        h = H_PRE.copy()
        h[5], h[4] = rotation, curve.bend[k]
        assert -PENETRATION_TOL < mj.distance(h, FINGER_GEOMS[4])[0] < STOP_TOL


def test_bad_inputs_name_the_problem():
    scene = K.placed_field(analytic_field("sphere", (0.03,)))
    with pytest.raises(ValueError, match="wrist_pos must be"):
        K.close_hand(hand, points, scene, jnp.zeros(2), jnp.zeros(3), jnp.asarray(H_PRE))
    with pytest.raises(ValueError, match="h_pre must have shape"):
        K.close_hand(hand, points, scene, jnp.zeros(3), jnp.eye(3), jnp.zeros(5))
    with pytest.raises(ValueError, match="steps >= 2"):
        K.close_hand(hand, points, scene, jnp.zeros(3), jnp.zeros(3), jnp.asarray(H_PRE), steps=1)
    with pytest.raises(ValueError, match="not in the model"):
        K.hand_points(hand, closing=("little", "pinky"))
    with pytest.raises(ValueError, match="pos \\(3,\\)"):
        K.placed_field(scene.field, jnp.zeros(2))


APPROACH_TRAVEL = 0.03  # m either side of the start pose
APPROACH_REF_STEP = 2.5e-4  # m, MuJoCo reference scan of the approach
APPROACH_PEN_TOL = 1e-3  # m, MuJoCo depth at our stop (the palm's 8 mm box lattice)
APPROACH_SHORT_TOL = 1.5e-3  # m, how far short of MuJoCo's first touch our stop may be
APPROACH_H = np.zeros(6)  # open hand, thumb not swung in
PALM_FACE = {"sphere": 0.03, "cylinder": 0.025, "box": 0.018}  # m, the primitive's extent towards the palm
_approach_batch = jax.jit(jax.vmap(K.approach_until_contact, in_axes=(None, None, 0, 0, 0, 0, None)))


def make_approach_case(kind: str, seed: int) -> dict:
    """The primitive in front of the palm, a gap of 0.5-2.5 cm along the palm normal (hand +x)."""
    rng = np.random.default_rng(100 + seed)
    size, _, rot_hand = PRIMITIVES[kind]
    palm = np.asarray(hand.site_pos)[hand.site_id("palm")]
    R_wh = Rotation.random(random_state=100 + seed)
    p_wh = np.array([0.1, -0.2, 0.4]) + rng.uniform(-0.05, 0.05, 3)
    p_ho = palm + np.array([PALM_FACE[kind] + rng.uniform(0.005, 0.025), rng.uniform(-0.01, 0.01),
                            rng.uniform(-0.01, 0.01)])
    R_ho = rot_hand * Rotation.from_rotvec(rng.normal(size=3) * 0.1)
    return dict(kind=kind, size=size, wrist_pos=p_wh, wrist_rot=R_wh, obj_pos=p_wh + R_wh.apply(p_ho),
                obj_rot=R_wh * R_ho)


def _mujoco_first_touch(case, travel):
    """First offset (m along hand +x, on an APPROACH_REF_STEP grid) where MuJoCo's hand-object distance is <= 0."""
    mj = MjScene(case)
    x_axis = case["wrist_rot"].as_matrix()[:, 0]
    for a in np.arange(-travel, travel + 1e-9, APPROACH_REF_STEP):
        mj.d.qpos[:3] = case["wrist_pos"] + a * x_axis
        if mj.distance(APPROACH_H, range(hand.ngeom))[0] <= 0.0:
            return a, mj
    return None, mj


def test_guarded_approach_stops_at_mujocos_first_touch():
    """The approach (jumps by the clearance, then the grid, then bisection) against a dense MuJoCo scan."""
    cases = [make_approach_case(kind, seed) for kind in PRIMITIVES for seed in SEEDS]
    far = dict(cases[0], obj_pos=cases[0]["obj_pos"] + np.array([0.0, 0.0, 0.5]))  # nothing in reach
    cases.append(far)
    scene, wrist_pos, wrist_rot, _ = stack_inputs(cases, np.float32)
    h_pre = jnp.zeros((len(cases), hand.nu), jnp.float32)
    offset, touched, clear_at_start = (np.asarray(x) for x in _approach_batch(
        hand, points, scene, wrist_pos, wrist_rot, h_pre, jnp.float32(APPROACH_TRAVEL)))
    assert clear_at_start.all()
    refs = []
    for i, case in enumerate(cases):
        ref, mj = _mujoco_first_touch(case, APPROACH_TRAVEL)
        refs.append(ref)
        if ref is None:
            assert not touched[i] and offset[i] == pytest.approx(APPROACH_TRAVEL), (i, offset[i])
            continue
        assert touched[i], (i, ref)
        mj.d.qpos[:3] = case["wrist_pos"] + offset[i] * case["wrist_rot"].as_matrix()[:, 0]
        depth = -mj.distance(APPROACH_H, range(hand.ngeom))[0]
        assert depth <= APPROACH_PEN_TOL, (i, depth)
        assert ref - APPROACH_SHORT_TOL <= offset[i] <= ref + APPROACH_PEN_TOL, (i, offset[i], ref)
    assert refs[-1] is None and all(r is not None for r in refs[:-1])  # the cases are built to touch


PRUNE_TOL = 1e-5  # m, approach offset with the leading points only vs with every point (float32)


def test_approach_points_lose_nothing():
    """The points that can lead a +x approach give the same stop as every point, on random poses and pre-shapes."""
    assert 0 < len(points.approach) < len(points.body)
    every = dataclasses.replace(points, approach=())
    rng = np.random.default_rng(7)
    cases = [make_approach_case(kind, seed) for kind in PRIMITIVES for seed in SEEDS]
    scene, wrist_pos, wrist_rot, _ = stack_inputs(cases, np.float32)
    wrist_pos = wrist_pos + jnp.asarray(rng.normal(0.0, 0.02, wrist_pos.shape), jnp.float32)
    wrist_rot = wrist_rot + jnp.asarray(rng.normal(0.0, 0.5, wrist_rot.shape), jnp.float32)
    h_pre = jnp.asarray(np.c_[rng.uniform(0.0, 0.3, (len(cases), 5)), rng.uniform(0.0, 1.0, len(cases))], jnp.float32)
    args = (scene, wrist_pos, wrist_rot, h_pre, jnp.float32(APPROACH_TRAVEL))
    leading = [np.asarray(x) for x in _approach_batch(hand, points, *args)]
    full = [np.asarray(x) for x in _approach_batch(hand, every, *args)]
    np.testing.assert_allclose(leading[0], full[0], atol=PRUNE_TOL)
    np.testing.assert_array_equal(leading[1], full[1])
    np.testing.assert_array_equal(leading[2], full[2])


_approach_table = jax.jit(jax.vmap(lambda *a: K.approach_until_contact(*a, table=True),
                                   in_axes=(None, None, 0, 0, 0, 0, None)))
TABLE_CASES = (  # (rotation of the hand, wrist height m): palm down, tilted 45 degrees down, horizontal
    (Rotation.from_euler("y", 90.0, degrees=True), 0.07),
    (Rotation.from_euler("y", 70.0, degrees=True) * Rotation.from_euler("x", 40.0, degrees=True), 0.055),
    (Rotation.from_euler("y", 45.0, degrees=True), 0.03),
    (Rotation.from_euler("z", 30.0, degrees=True) * Rotation.from_euler("x", 90.0, degrees=True), 0.10),
)


def _table_cases():
    cases = []
    for rotation, z in TABLE_CASES:
        case = make_case("sphere", 12)
        case.update(wrist_rot=rotation, wrist_pos=np.array([0.0, 0.0, z]), obj_pos=np.array([0.5, 0.5, 0.5]))
        cases.append(case)
    return cases


def test_guarded_approach_with_the_table_stops_at_mujocos_first_table_touch():
    """With ``table=True`` the approach stops where MuJoCo's hand first meets the table plane (a dense scan),
    nothing to grasp in reach; a horizontal approach never meets it and slides the whole travel, as without."""
    cases = _table_cases()
    scene, wrist_pos, wrist_rot, _ = stack_inputs(cases, np.float32)
    h_pre = jnp.zeros((len(cases), hand.nu), jnp.float32)
    args = (hand, points, scene, wrist_pos, wrist_rot, h_pre, jnp.float32(APPROACH_TRAVEL))
    offset, touched, clear = (np.asarray(x) for x in _approach_table(*args))
    plain_offset, plain_touched, _ = (np.asarray(x) for x in _approach_batch(*args))
    assert clear.all() and not plain_touched.any()
    np.testing.assert_allclose(plain_offset, APPROACH_TRAVEL)
    for i, case in enumerate(cases):
        mj = MjScene(case)
        x_axis = case["wrist_rot"].as_matrix()[:, 0]
        first = None
        for a in np.arange(-APPROACH_TRAVEL, APPROACH_TRAVEL + 1e-9, APPROACH_REF_STEP):
            mj.d.qpos[:3] = case["wrist_pos"] + a * x_axis
            if mj.distance(APPROACH_H, range(hand.ngeom), to=mj.table)[0] <= 0.0:
                first = a
                break
        if first is None:  # the horizontal approach
            assert x_axis[2] > -1e-6 and not touched[i] and offset[i] == pytest.approx(APPROACH_TRAVEL), i
            continue
        assert touched[i], (i, first)
        mj.d.qpos[:3] = case["wrist_pos"] + offset[i] * x_axis
        gap = mj.distance(APPROACH_H, range(hand.ngeom), to=mj.table)[0]
        assert -TABLE_TOL - 1e-6 <= gap < APPROACH_SHORT_TOL, (i, gap)
        assert first - APPROACH_SHORT_TOL <= offset[i] <= first + APPROACH_REF_STEP, (i, offset[i], first)
    assert sum(touched) == 3


RAISE_TOL = 1e-5  # m, MuJoCo's table distance of the raised hand at the approach's start (float32 pose)
_raise = jax.jit(jax.vmap(K.raise_above_table, in_axes=(None, None, 0, 0, 0, None)))


def test_raise_above_table_lifts_a_hand_in_the_table_just_clear_of_it():
    """Hands sampled partly under the table are raised along world z until MuJoCo puts the pre-shaped hand,
    at the approach's start, on the table plane; hands already above it keep their pose exactly."""
    cases = _table_cases()
    low = [dict(c, wrist_pos=c["wrist_pos"] - np.array([0.0, 0.0, 0.08])) for c in cases]
    high = [dict(c, wrist_pos=c["wrist_pos"] + np.array([0.0, 0.0, 0.1])) for c in cases]
    _, wrist_pos, wrist_rot, _ = stack_inputs(low + high, np.float32)
    h_pre = jnp.asarray(np.tile(H_PRE, (len(low + high), 1)), jnp.float32)
    raised = np.asarray(_raise(hand, points, wrist_pos, wrist_rot, h_pre, jnp.float32(APPROACH_TRAVEL)))
    np.testing.assert_array_equal(raised[:, :2], np.asarray(wrist_pos)[:, :2])
    for i, case in enumerate(low + high):
        mj = MjScene(case)
        start = case["wrist_rot"].as_matrix()[:, 0] * -APPROACH_TRAVEL
        if i >= len(low):
            assert raised[i, 2] == np.float32(case["wrist_pos"][2]), i
            mj.d.qpos[:3] = case["wrist_pos"] + start
            assert mj.distance(H_PRE, range(hand.ngeom), to=mj.table)[0] > 0.0
            continue
        mj.d.qpos[:3] = case["wrist_pos"] + start
        assert mj.distance(H_PRE, range(hand.ngeom), to=mj.table)[0] < -0.01, i  # in the table before
        mj.d.qpos[:3] = raised[i] + start
        assert abs(mj.distance(H_PRE, range(hand.ngeom), to=mj.table)[0]) < RAISE_TOL, i
