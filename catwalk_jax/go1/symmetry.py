"""The Go1's left/right mirror: observations, actions and physics state as signed permutations.

Mirroring is the reflection through the robot's sagittal (body x-z) plane, y -> -y. Every map
here is a static signed permutation, `y[..., k] = sign[k] * x[..., index[k]]`, built once with
NumPy and applied with jnp (jit- and vmap-safe, any leading axes). Each is an involution.

Frames (MuJoCo's free joint: world linear velocity, body angular velocity):
  * polar vectors (positions, linear velocities, gravity, CoM offsets): y negated;
  * axial vectors (angular velocities): x and z negated, y kept;
  * quaternion (w, x, y, z) -> (w, -x, y, -z) (R -> M R M, M = diag(1, -1, 1)), so roll and
    yaw change sign, pitch does not;
  * command (vx, vy, yaw rate) -> (vx, -vy, -yaw rate);
  * joints (Unitree order FR, FL, RR, RL x hip abduction, thigh, calf): legs FR <-> FL and
    RR <-> RL swap; abduction (axis x on both sides) changes sign, thigh and calf (axis y on
    both sides) keep theirs (M R_y(q) M = R_y(q), M R_x(q) M = R_x(-q)).

Joint positions relative to the default pose mirror exactly: model.DEFAULT_POSE has opposite
abductions left and right (FR/RR +0.1, FL/RL -0.1) and equal thigh and calf angles, so
mirror(q0) = q0 and therefore mirror(q - q0) = mirror(q) - q0. The action (target = q0 +
scale * action) mirrors the same way.

Critic (235 or 262): the noise-free 48 as the policy's | the 17 x 11 x-major scan with its y
axis reversed (terrain.SCAN_Y is symmetric) | contacts 4 and clearances 4 with legs swapped |
domain randomization 19: friction, added mass kept, CoM (x, -y, z), motor strength swapped per
joint (no sign: a gain), Kp, Kd scale kept.

The physics is mirror-equivariant only as far as the model is: catwalk_jax/assets/go1.xml
(Unitree's description) puts the trunk's centre of mass 2 mm to the left (y = +0.002) with
slightly tilted principal axes, and gives all four calves the same CoM y (+0.98 mm) and
inertia axes instead of mirrored ones. `symmetrize_model` removes exactly those asymmetries
(tests/test_symmetry.py measures them and checks the env against the symmetrized model).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from catwalk_jax import terrain as terrain_lib
from catwalk_jax.rl.contract import Mirror, Observation

POLICY_DIM = 48
NUM_SCAN = len(terrain_lib.SCAN_X) * len(terrain_lib.SCAN_Y)  # 187
CRITIC_DIMS = (POLICY_DIM + NUM_SCAN, POLICY_DIM + NUM_SCAN + 77)  # 235, 312 (extras)


@dataclasses.dataclass(frozen=True, eq=False)
class SignedPermutation:
    """y[..., k] = sign[k] * x[..., index[k]] (host arrays, [D] each)."""

    index: np.ndarray
    sign: np.ndarray

    def __call__(self, x: jax.Array) -> jax.Array:
        x = jnp.asarray(x)
        if x.shape[-1] != len(self.index):
            raise ValueError(f"mirror of size {len(self.index)} got a [..., {x.shape[-1]}] array")
        y = jnp.take(x, jnp.asarray(self.index), axis=-1)
        if x.dtype == jnp.bool_:
            assert np.all(self.sign == 1), "a bool array cannot change sign"
            return y
        return y * jnp.asarray(self.sign, x.dtype)

    @property
    def matrix(self) -> np.ndarray:
        """[D, D] the map as a matrix (y = P x)."""
        p = np.zeros((len(self.index),) * 2)
        p[np.arange(len(self.index)), self.index] = self.sign
        return p

    def is_involution(self) -> bool:
        return bool(np.array_equal(self.index[self.index], np.arange(len(self.index)))
                    and np.all(self.sign * self.sign[self.index] == 1))


def _concat(*parts: SignedPermutation) -> SignedPermutation:
    index, sign, offset = [], [], 0
    for p in parts:
        index.append(p.index + offset)
        sign.append(p.sign)
        offset += len(p.index)
    return SignedPermutation(np.concatenate(index), np.concatenate(sign).astype(np.float32))


def _signs(*signs: float) -> SignedPermutation:
    """Components kept in place, each times its sign."""
    return SignedPermutation(np.arange(len(signs)), np.asarray(signs, np.float32))


# Legs FR, FL, RR, RL -> FL, FR, RL, RR.
LEG_SWAP = np.array([1, 0, 3, 2])
LEGS = SignedPermutation(LEG_SWAP, np.ones(4, np.float32))
# Joint k = 3 * leg + part: the mirror leg's same part; abduction negated.
JOINTS = SignedPermutation((3 * LEG_SWAP[:, None] + np.arange(3)).ravel(),
                           np.tile(np.array([-1.0, 1.0, 1.0], np.float32), 4))
# A per-joint factor (motor strength, damping, torque limit, ...): the mirror joint's, unsigned.
JOINT_FACTORS = dataclasses.replace(JOINTS, sign=np.ones(12, np.float32))

POLAR = _signs(1, -1, 1)  # linear velocity, gravity, positions
AXIAL = _signs(-1, 1, -1)  # angular velocity
COMMAND = _signs(1, -1, -1)  # vx, vy, yaw rate


def _scan_flip() -> SignedPermutation:
    nx, ny = len(terrain_lib.SCAN_X), len(terrain_lib.SCAN_Y)
    assert np.allclose(terrain_lib.SCAN_Y[::-1], -terrain_lib.SCAN_Y), "scan y not symmetric"
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")  # x-major: i * ny + j
    return SignedPermutation((i * ny + (ny - 1 - j)).ravel(), np.ones(nx * ny, np.float32))


SCAN = _scan_flip()
POLICY = _concat(POLAR, AXIAL, POLAR, COMMAND, JOINTS, JOINTS, JOINTS)  # 48
# friction, mass | CoM | motor strength | Kp, Kd | damping | friction loss | armature |
# contact time constant | torque limits | latency: per-joint factors follow their joint.
DOMAIN_RAND = _concat(_signs(1, 1), POLAR, JOINT_FACTORS, _signs(1, 1), JOINT_FACTORS,
                      JOINT_FACTORS, JOINT_FACTORS, _signs(1), JOINT_FACTORS, _signs(1))  # 69
EXTRAS = _concat(LEGS, LEGS, DOMAIN_RAND)  # 77
CRITIC = {CRITIC_DIMS[0]: _concat(POLICY, SCAN), CRITIC_DIMS[1]: _concat(POLICY, SCAN, EXTRAS)}
# Physics state: qpos 19 = base xyz | quat wxyz | joints; qvel 18 = world lin | body ang | joints.
QPOS = _concat(POLAR, _signs(1, -1, 1, -1), JOINTS)
QVEL = _concat(POLAR, AXIAL, JOINTS)
assert POLICY.sign.shape == (48,) and DOMAIN_RAND.sign.shape == (69,)


def mirror_policy_obs(x: jax.Array) -> jax.Array:
    """[..., 48] policy observation -> its mirror."""
    return POLICY(x)


def mirror_critic_obs(x: jax.Array) -> jax.Array:
    """[..., 235] or [..., 312] (privileged extras) critic observation -> its mirror."""
    if x.shape[-1] not in CRITIC:
        raise ValueError(f"critic mirror: size {x.shape[-1]} is none of {CRITIC_DIMS}")
    return CRITIC[x.shape[-1]](x)


def mirror_actions(a: jax.Array) -> jax.Array:
    """[..., 12] action (or any Unitree-order joint vector) -> its mirror."""
    return JOINTS(a)


def mirror_observation(obs: Observation) -> Observation:
    """Policy and critic fields mirrored; a blind ([..., 0]) depth field passes through."""
    if obs.depth.shape[-1] != 0:
        raise NotImplementedError("no depth-image mirror (the front camera sits 12.5 mm off "
                                  "the sagittal plane); symmetry is for blind policies")
    return obs.replace(policy=mirror_policy_obs(obs.policy), critic=mirror_critic_obs(obs.critic))


def go1_mirror() -> Mirror:
    """The Go1's mirror in the learner's contract (types.Mirror), for ppo.make_train_step."""
    return Mirror(obs=mirror_observation, action=mirror_actions)


def mirror_qpos(qpos: jax.Array) -> jax.Array:
    """[..., 19] free-joint qpos (base xyz, quat wxyz) + 12 joints -> the mirror about y = 0."""
    return QPOS(qpos)


def mirror_qvel(qvel: jax.Array) -> jax.Array:
    """[..., 18] qvel (world lin vel, body ang vel, 12 joints), or qacc -> its mirror."""
    return QVEL(qvel)


def mirror_env_state(state: Any) -> Any:
    """An env.EnvState (or a batch) mirrored about the world x-z plane, for tests and analysis.

    Mirrors what the next step reads: the physics inputs (qpos, qvel, the solver's warm
    start), command, target heading, the last two actions, feet air time and contact memory,
    the tile origin, the episode's domain randomization and the observations. `signals` and
    `metrics` (outputs of the last step) are left as they are. The terrain must itself be
    symmetric about y = 0 (flat ground is) for the mirror to be a state of the same env.
    """
    data = state.data.replace(
        qpos=mirror_qpos(state.data.qpos), qvel=mirror_qvel(state.data.qvel),
        qacc_warmstart=mirror_qvel(state.data.qacc_warmstart),
    )  # fmt: skip
    r = state.rand
    rand = r.replace(
        com_offset=POLAR(r.com_offset), motor_strength=JOINT_FACTORS(r.motor_strength),
        damping=JOINT_FACTORS(r.damping), frictionloss=JOINT_FACTORS(r.frictionloss),
        armature_scale=JOINT_FACTORS(r.armature_scale),
        torque_limit_scale=JOINT_FACTORS(r.torque_limit_scale),
    )  # fmt: skip
    return state.replace(
        data=data, obs=mirror_observation(state.obs), final_obs=mirror_observation(state.final_obs),
        command=COMMAND(state.command), last_action=JOINTS(state.last_action),
        last_last_action=JOINTS(state.last_last_action), feet_air_time=LEGS(state.feet_air_time),
        last_contact=LEGS(state.last_contact), origin=POLAR(state.origin), rand=rand,
        heading=None if state.heading is None else -state.heading,
    )  # fmt: skip


# ---------------------------------------------------------------------------------------------
# The model's own symmetry.

_M = np.diag([1.0, -1.0, 1.0])


def _inertia_world(mj_model: mujoco.MjModel, body: int) -> tuple[np.ndarray, np.ndarray]:
    """(CoM [3], inertia tensor [3, 3]) of a body in its own frame."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, mj_model.body_iquat[body])
    rot = rot.reshape(3, 3)
    return mj_model.body_ipos[body].copy(), rot @ np.diag(mj_model.body_inertia[body]) @ rot.T


def mirror_partner(name: str) -> str:
    """Body name of the mirror partner ("FR_calf" -> "FL_calf", "trunk" -> "trunk")."""
    swap = {"FR": "FL", "FL": "FR", "RR": "RL", "RL": "RR"}
    head, _, tail = name.partition("_")
    return f"{swap[head]}_{tail}" if head in swap else name


def model_asymmetry(mj_model: mujoco.MjModel) -> dict[str, dict[str, float]]:
    """Per body (of the robot), how far it is from the mirror of its partner: body position,
    mass, CoM (m) and inertia tensor (relative Frobenius) differences; exact zeros are left out.
    """
    out = {}
    for b in range(1, mj_model.nbody):
        name = mj_model.body(b).name
        partner = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, mirror_partner(name))
        if partner < 0:
            continue
        com, inertia = _inertia_world(mj_model, b)
        com_p, inertia_p = _inertia_world(mj_model, partner)
        diff = {
            "pos": float(np.abs(mj_model.body_pos[b] - _M @ mj_model.body_pos[partner]).max()),
            "mass": float(abs(mj_model.body_mass[b] - mj_model.body_mass[partner])),
            "com": float(np.abs(com - _M @ com_p).max()),
            "inertia": float(np.linalg.norm(inertia - _M @ inertia_p @ _M)
                             / np.linalg.norm(inertia)),
        }
        diff = {k: v for k, v in diff.items() if v > 1e-9}
        if diff:
            out[name] = diff
    return out


def symmetrize_model(mj_model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy whose bodies are exact mirrors of their partners (the average of each body and
    its partner's mirror: CoM, inertia tensor), with MuJoCo's derived constants recomputed."""
    out = copy.copy(mj_model)
    for b in range(1, out.nbody):
        partner = mujoco.mj_name2id(out, mujoco.mjtObj.mjOBJ_BODY,
                                    mirror_partner(out.body(b).name))
        if partner < 0:
            continue
        com, inertia = _inertia_world(mj_model, b)
        com_p, inertia_p = _inertia_world(mj_model, partner)
        com, inertia = 0.5 * (com + _M @ com_p), 0.5 * (inertia + _M @ inertia_p @ _M)
        moments, axes = np.linalg.eigh(inertia)
        if np.linalg.det(axes) < 0:
            axes[:, 0] = -axes[:, 0]
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, axes.ravel())
        out.body_ipos[b], out.body_inertia[b], out.body_iquat[b] = com, moments, quat
    mujoco.mj_setConst(out, mujoco.MjData(out))
    return out

