"""Forward kinematics against MuJoCo C (mj_kinematics), pytorch-kinematics and finite differences."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from edgs_jax import kernels as K
from edgs_jax import robots

POS_TOL_F64 = 1e-10  # m, float64 vs MuJoCo C
POS_TOL_F32 = 1e-5  # m, float32 vs MuJoCo C (float64)
ROT_TOL_F64 = 1e-10  # quaternion / rotation-matrix entries, float64
ROT_TOL_F32 = 1e-5  # same, float32
PK_TOL = 1e-6  # vs pytorch-kinematics: it stores frame offsets in float32 even in a float64 chain
FD_STEP = 1e-6  # rad, central finite differences
FD_TOL = 1e-7  # m/rad, Jacobian vs finite differences
NUM_CONFIGS = 24
TIP_SITES = ("little_tip", "ring_tip", "middle_tip", "index_tip", "thumb_tip")
MODELS = {"hand": robots.inspire_hand, "ur5": robots.ur5, "ur5_hand": robots.ur5_with_hand}

# Compiled once per model and dtype, shared by the tests below (shapes (NUM_CONFIGS, nq)).
_batched_frames = jax.jit(jax.vmap(K.frames, in_axes=(None, 0)))  # float64: every frame
_batched_fk = jax.jit(jax.vmap(K.forward_kinematics, in_axes=(None, 0)))  # float32: bodies
_fk_batch = jax.jit(K.forward_kinematics_batch, static_argnames="chunk")


def _random_qpos(model, n, seed):
    """(n, nq) uniform within every joint's range (all models here are hinge-only)."""
    lo, hi = np.asarray(model.jnt_range).T
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, model.nq))


def _mujoco_frames(path, qpos):
    """MuJoCo C mj_kinematics frames for each row of qpos."""
    m = mujoco.MjModel.from_xml_path(path)
    d = mujoco.MjData(m)
    out = {k: [] for k in ("xpos", "xquat", "geom_xpos", "geom_xmat", "site_xpos", "site_xmat")}
    for q in qpos:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        for k in out:
            out[k].append(np.array(getattr(d, k)))
    return {k: np.stack(v) for k, v in out.items()}


def _same_up_to_sign(q_ours, q_ref):
    """Per-quaternion distance allowing q ~ -q: (..., 4) -> (...)."""
    return np.minimum(np.abs(q_ours - q_ref).max(-1), np.abs(q_ours + q_ref).max(-1))


@pytest.mark.parametrize("name", sorted(MODELS))
def test_fk_matches_mujoco_float64(name):
    model = MODELS[name]()
    qpos = _random_qpos(model, NUM_CONFIGS, seed=sorted(MODELS).index(name))
    ref = _mujoco_frames(model.mjcf_path, qpos)
    kin = _batched_frames(model, jnp.asarray(qpos))
    assert kin.xpos.dtype == np.float64 and kin.xpos.shape == ref["xpos"].shape
    for key in ("xpos", "geom_xpos", "site_xpos"):
        np.testing.assert_allclose(np.asarray(getattr(kin, key)), ref[key], atol=POS_TOL_F64, rtol=0, err_msg=key)
    for key in ("geom_xmat", "site_xmat"):
        ours = np.asarray(getattr(kin, key)).reshape(ref[key].shape)
        np.testing.assert_allclose(ours, ref[key], atol=ROT_TOL_F64, rtol=0, err_msg=key)
    assert _same_up_to_sign(np.asarray(kin.xquat), ref["xquat"]).max() < ROT_TOL_F64
    np.testing.assert_array_equal(np.asarray(kin.xpos[:, 0]), 0.0)  # the world body
    np.testing.assert_array_equal(np.asarray(kin.xquat[:, 0]), np.tile([1.0, 0, 0, 0], (NUM_CONFIGS, 1)))


@pytest.mark.parametrize("name", sorted(MODELS))
def test_fk_matches_mujoco_float32(name):
    model = MODELS[name]()
    qpos = _random_qpos(model, NUM_CONFIGS, seed=sorted(MODELS).index(name))
    ref = _mujoco_frames(model.mjcf_path, qpos)
    xpos, xquat = _batched_fk(model, jnp.asarray(qpos, jnp.float32))
    assert xpos.dtype == np.float32 and xquat.dtype == np.float32
    np.testing.assert_allclose(np.asarray(xpos, np.float64), ref["xpos"], atol=POS_TOL_F32, rtol=0)
    assert _same_up_to_sign(np.asarray(xquat, np.float64), ref["xquat"]).max() < ROT_TOL_F32


def test_batch_layout_equals_vmap():
    """forward_kinematics_batch (chunks of 7 with a remainder of 3) == vmap(forward_kinematics)."""
    model = robots.ur5_with_hand()
    qpos = jnp.asarray(_random_qpos(model, NUM_CONFIGS, seed=sorted(MODELS).index("ur5_hand")))
    kin = _batched_frames(model, qpos)
    xpos, xquat = _fk_batch(model, qpos, chunk=7)
    np.testing.assert_allclose(np.asarray(xpos), np.asarray(kin.xpos), atol=1e-14)
    np.testing.assert_allclose(np.asarray(xquat), np.asarray(kin.xquat), atol=1e-14)


_ALL_JOINT_KINDS = """
<mujoco><worldbody>
  <body name="free" pos="0.1 0 0.3"><freejoint/><geom size="0.02"/>
    <body name="ball" pos="0 0.1 0" quat="0.9 0.1 0.3 0.2"><joint type="ball" pos="0.01 0.02 -0.03"/><geom size="0.02"/>
      <body name="slide" pos="0.05 0 0" euler="0.3 -0.2 0.1"><joint type="slide" axis="0.3 0.4 0.5"/><geom size="0.02"/>
        <body name="hinge" pos="0 0 0.07" euler="0.1 0.5 -0.4"><joint axis="1 1 0" pos="0.02 -0.01 0.03" ref="0.2"/>
          <geom size="0.02"/><site name="tip" pos="0.03 0 0.01" quat="0.8 0.2 0.4 0.1"/>
          <body name="fixed" pos="0.02 0.03 0.04" quat="0.5 0.5 -0.5 0.5"><geom size="0.01"/></body>
        </body></body></body></body>
  <body name="hinge_on_world" pos="-0.2 0 0"><joint axis="0 0 1" pos="0.05 0 0"/><geom size="0.02"/></body>
</worldbody></mujoco>
"""


def test_every_joint_kind_matches_mujoco(tmp_path):
    """Free, ball, slide, hinge with anchor and reference angle, fixed bodies: vs mj_kinematics."""
    path = tmp_path / "joints.xml"
    path.write_text(_ALL_JOINT_KINDS)
    model = robots.load_mjcf(path)
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(9)
    qpos = rng.normal(size=(5, m.nq))  # unnormalised quaternions: both sides normalise
    fk = jax.jit(jax.vmap(K.frames, in_axes=(None, 0)))
    kin = fk(model, jnp.asarray(qpos))
    for i in range(5):
        d.qpos[:] = qpos[i]
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(np.asarray(kin.xpos[i]), d.xpos, atol=POS_TOL_F64)
        assert _same_up_to_sign(np.asarray(kin.xquat[i]), d.xquat).max() < ROT_TOL_F64
        np.testing.assert_allclose(np.asarray(kin.site_xpos[i]), d.site_xpos, atol=POS_TOL_F64)
        np.testing.assert_allclose(np.asarray(kin.site_xmat[i]).reshape(-1, 9), d.site_xmat, atol=ROT_TOL_F64)


def _pk_chain(path):
    import pytorch_kinematics as pk
    import pytorch_kinematics.mjcf as pk_mjcf
    import torch

    # pytorch-kinematics 0.10 keys its joint-type map by enum; MuJoCo returns ints.
    pk_mjcf.JOINT_TYPE_MAP = {int(k): v for k, v in pk_mjcf.JOINT_TYPE_MAP.items()}
    default = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)  # its offsets are built in the default dtype
    try:
        return pk.build_chain_from_mjcf(Path(path).read_text()).to(dtype=torch.float64)
    finally:
        torch.set_default_dtype(default)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_fk_matches_pytorch_kinematics(name):
    """Body and site frames vs pytorch-kinematics's own MJCF reading of the same file (all joints fed)."""
    import torch

    model = MODELS[name]()
    chain = _pk_chain(model.mjcf_path)
    qpos = _random_qpos(model, NUM_CONFIGS, seed=11)
    joint_order = [model.joint_id(n) for n in chain.get_joint_parameter_names()]
    th = torch.as_tensor(qpos[:, [model.jnt_qposadr[j] for j in joint_order]])
    frames = chain.forward_kinematics(th)
    kin = _batched_frames(model, jnp.asarray(qpos))
    xmat = np.asarray(kin.xmat)
    for b, body in enumerate(model.body_names[1:], start=1):
        T = frames[body].get_matrix().numpy()
        np.testing.assert_allclose(np.asarray(kin.xpos[:, b]), T[:, :3, 3], atol=PK_TOL, err_msg=body)
        np.testing.assert_allclose(xmat[:, b], T[:, :3, :3], atol=PK_TOL, err_msg=body)
    for s, site in enumerate(model.site_names):
        T = frames[site].get_matrix().numpy()
        np.testing.assert_allclose(np.asarray(kin.site_xpos[:, s]), T[:, :3, 3], atol=PK_TOL, err_msg=site)
        np.testing.assert_allclose(np.asarray(kin.site_xmat[:, s]), T[:, :3, :3], atol=PK_TOL, err_msg=site)


def _tips(qpos):
    return K.site_positions(robots.inspire_hand(), qpos, TIP_SITES).reshape(-1)


_tip_jacobian = jax.jit(jax.jacrev(_tips))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fingertip_gradients_match_finite_differences(seed):
    model = robots.inspire_hand()
    tips = [model.site_id(n) for n in TIP_SITES]
    qpos = _random_qpos(model, 1, seed=100 + seed)[0]
    jac = np.asarray(_tip_jacobian(jnp.asarray(qpos)))  # (15, 12)
    steps = np.eye(model.nq) * FD_STEP
    assert 2 * model.nq == NUM_CONFIGS  # +- steps share the compiled batch
    sites = np.asarray(_batched_frames(model, jnp.asarray(np.concatenate([qpos + steps, qpos - steps]))).site_xpos)
    plus, minus = sites[: model.nq, tips].reshape(model.nq, -1), sites[model.nq :, tips].reshape(model.nq, -1)
    fd = ((plus - minus) / (2 * FD_STEP)).T
    np.testing.assert_allclose(jac, fd, atol=FD_TOL, rtol=0)
    assert np.abs(jac).max() > 0.01  # fingertips do move with their joints


def test_fingertip_jacobian_structure():
    """Each fingertip depends on its own finger's joints only (a reference-free sanity check of the tree)."""
    model = robots.inspire_hand()
    jac = np.asarray(_tip_jacobian(jnp.asarray(_random_qpos(model, 1, seed=5)[0]))).reshape(5, 3, model.nq)
    fingers = ("little", "ring", "middle", "index", "thumb")
    for f, finger in enumerate(fingers):
        own = [model.jnt_qposadr[j] for j, n in enumerate(model.jnt_names) if n.startswith(finger)]
        other = np.setdiff1d(np.arange(model.nq), own)
        assert np.abs(jac[f][:, other]).max() == 0.0
        assert np.all(np.abs(jac[f][:, own]).max(axis=0) > 1e-3)


def test_single_call_does_not_retrace_and_equals_batched():
    traces = []

    def fk(model, qpos):
        traces.append(1)
        return K.forward_kinematics(model, qpos)

    fk_jit = jax.jit(fk)
    model = robots.inspire_hand()
    qpos = _random_qpos(model, NUM_CONFIGS, seed=0)
    batched = _batched_frames(model, jnp.asarray(qpos))
    for i in range(3):
        xpos, xquat = fk_jit(model if i < 2 else robots.inspire_hand(), jnp.asarray(qpos[i]))
        np.testing.assert_allclose(np.asarray(xpos), np.asarray(batched.xpos[i]), atol=1e-14)
        np.testing.assert_allclose(np.asarray(xquat), np.asarray(batched.xquat[i]), atol=1e-14)
    assert len(traces) == 1


def test_bad_qpos_is_rejected_with_a_clear_error():
    model = robots.inspire_hand()
    with pytest.raises(ValueError, match=r"qpos must have shape \(12,\)"):
        K.forward_kinematics(model, jnp.zeros(11))
    with pytest.raises(TypeError, match="floating"):
        K.forward_kinematics(model, jnp.zeros(12, jnp.int32))
