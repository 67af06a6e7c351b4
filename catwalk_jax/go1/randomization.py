"""Domain randomization and pushes for the Go1 env.

Per episode (sampled at every reset, kept for the episode):
- ground friction: the terrain geom's sliding friction (it has priority, so MuJoCo uses it for
  every foot contact). Set per env by replacing `geom_friction` of the mjx model inside the
  vmapped step, which makes that one model field a per-env leaf (the rest stays shared).
- added trunk mass and trunk centre-of-mass offset: `body_mass` / `body_ipos` of the trunk,
  per env in the same way. The trunk inertia is left unchanged (as legged_gym does).
- motor strength (per joint) and PD gain scales: applied in the PD law, no model change.
- joint damping, joint friction loss and armature (rotor inertia) of the 12 leg joints:
  `dof_damping` / `dof_frictionloss` / `dof_armature` per env. MJX makes friction-loss
  constraint rows only for dofs whose model value is > 0 when the model is put on the device,
  so with `frictionloss` on the model is built with `frictionloss_build_value` on the leg dofs
  (go1/build.py); a sampled 0 then gives a row with no force.
- foot contact softness: the time constant of the terrain geom's `geom_solref` per env. The
  terrain has priority over the feet, and MuJoCo (MJX too) then takes solref, solimp and
  friction of the contact from the priority geom instead of mixing the two geoms'.
- motor torque limits: one scale per joint on the PD torque clip and on the motor's
  `actuator_ctrlrange` (per env), which MuJoCo clips the torque to as well.
- actuation latency of k = 0, 1 or 2 control steps: the physics applies the action of k steps
  earlier (`delayed_action`); the policy still observes its own last output, as on a robot.

Pushes: at random intervals a velocity U(-v, v) is added to the base's world x and y velocity.

Which model fields are replaced is static (`RandomizationConfig` flags; off means no model
change at all); every range is a dynamic leaf, so evaluation turns all of it off without a
recompile (`RandomizationParams.nominal()` ranges).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from catwalk_jax._mjx import mjx
from catwalk_jax.go1 import model as go1


@dataclasses.dataclass(frozen=True)
class RandomizationConfig:
    """Host-side randomization settings (flags static, ranges become `RandomizationParams`).

    Attributes:
      friction: randomize ground friction (static: makes `geom_friction` per env).
      friction_range: (low, high) sliding friction.
      added_mass: randomize trunk mass (static: makes `body_mass` per env).
      added_mass_range: (low, high) kg added to the trunk.
      com_offset: randomize the trunk centre of mass (static: makes `body_ipos` per env).
      com_offset_range: half-width in m of a uniform offset on x, y and z.
      motor_strength_range: (low, high) factor on each joint's PD torque.
      kp_scale_range, kd_scale_range: (low, high) factors on Kp and Kd (one per env).
      push_interval_s: (low, high) seconds between pushes.
      push_vel_xy: largest |dv| in m/s added to the base x and y velocity; 0 disables.
      damping: randomize leg joint damping (static: makes `dof_damping` per env).
      damping_range: (low, high) N m s/rad per joint.
      frictionloss: randomize leg joint friction loss (static: `dof_frictionloss` per env, and
        friction-loss constraint rows in the model).
      frictionloss_range: (low, high) N m per joint.
      armature: randomize leg joint armature (static: makes `dof_armature` per env).
      armature_scale_range: (low, high) factor on each joint's MJCF armature.
      contact_softness: randomize the ground contact's solref time constant (static: makes
        `geom_solref` per env).
      contact_timeconst_range: (low, high) s, solref time constant of the terrain geom.
      torque_limit: randomize the motor torque limits (static: `actuator_ctrlrange` per env).
      torque_limit_scale_range: (low, high) factor on each joint's torque limit.
      latency: delay the applied action (static: selects a delayed action in the step).
      latency_probs: probabilities of a delay of 0, 1 and 2 control steps.
    """

    friction: bool = True
    friction_range: tuple[float, float] = (0.5, 1.25)
    added_mass: bool = True
    added_mass_range: tuple[float, float] = (-1.0, 2.0)
    com_offset: bool = True
    com_offset_range: float = 0.02
    motor_strength_range: tuple[float, float] = (0.9, 1.1)
    kp_scale_range: tuple[float, float] = (0.9, 1.1)
    kd_scale_range: tuple[float, float] = (0.9, 1.1)
    push_interval_s: tuple[float, float] = (10.0, 15.0)
    push_vel_xy: float = 1.0
    # Ranges chosen to bracket an independent Go1 test model (0.6 N m s/rad of damping, 1.0 on
    # the abduction joints, 0.2 N m of friction loss) and this MJCF's 0 of both.
    damping: bool = False
    damping_range: tuple[float, float] = (0.0, 1.2)
    frictionloss: bool = False
    frictionloss_range: tuple[float, float] = (0.0, 0.4)
    # Chosen to bracket the MJCF's armature of 0.01 kg m^2 by a factor of 2 either way.
    armature: bool = False
    armature_scale_range: tuple[float, float] = (0.5, 2.0)
    # Chosen to bracket MuJoCo's default solref time constant of 0.02 s; the lower end stays
    # above MuJoCo's floor of 2 physics steps (0.008 s at 0.004 s), below which it is clamped.
    contact_softness: bool = False
    contact_timeconst_range: tuple[float, float] = (0.01, 0.04)
    # Chosen to bracket the MJCF's limits (Unitree's 23.7 / 35.55 N m): a worn or hot motor
    # gives less, the rated peak is not a hard bound of every unit.
    torque_limit: bool = False
    torque_limit_scale_range: tuple[float, float] = (0.8, 1.1)
    # Chosen to bracket one 50 Hz step of the Go1's policy-to-motor delay (about 20 ms).
    latency: bool = False
    latency_probs: tuple[float, float, float] = (0.25, 0.5, 0.25)

    @property
    def frictionloss_build_value(self) -> float:
        """N m of friction loss the leg dofs get in the built model (0 when off)."""
        return float(sum(self.frictionloss_range) / 2) if self.frictionloss else 0.0


MAX_LATENCY_STEPS = 2  # the delay line is the state's last two actions


@struct.dataclass
class RandomizationParams:
    """Dynamic ranges (pytree leaves) of `RandomizationConfig`."""

    friction_range: jax.Array
    added_mass_range: jax.Array
    com_offset_range: jax.Array
    motor_strength_range: jax.Array
    kp_scale_range: jax.Array
    kd_scale_range: jax.Array
    push_interval_s: jax.Array
    push_vel_xy: jax.Array
    damping_range: jax.Array
    frictionloss_range: jax.Array
    armature_scale_range: jax.Array
    contact_timeconst_range: jax.Array
    torque_limit_scale_range: jax.Array
    latency_probs: jax.Array

    @classmethod
    def from_config(cls, cfg: RandomizationConfig) -> RandomizationParams:
        f = lambda v: jnp.asarray(v, jnp.float32)
        return cls(
            friction_range=f(cfg.friction_range),
            added_mass_range=f(cfg.added_mass_range),
            com_offset_range=f(cfg.com_offset_range),
            motor_strength_range=f(cfg.motor_strength_range),
            kp_scale_range=f(cfg.kp_scale_range),
            kd_scale_range=f(cfg.kd_scale_range),
            push_interval_s=f(cfg.push_interval_s),
            push_vel_xy=f(cfg.push_vel_xy),
            damping_range=f(cfg.damping_range),
            frictionloss_range=f(cfg.frictionloss_range),
            armature_scale_range=f(cfg.armature_scale_range),
            contact_timeconst_range=f(cfg.contact_timeconst_range),
            torque_limit_scale_range=f(cfg.torque_limit_scale_range),
            latency_probs=f(cfg.latency_probs),
        )

    def nominal(self, friction: float = 1.0) -> RandomizationParams:
        """The same ranges collapsed to the nominal robot, no pushes (for evaluation).

        Nominal is the MJCF: no joint damping or friction loss, its armature, solref time
        constant and torque limits, no latency.
        """
        one = jnp.ones(2, jnp.float32)
        return self.replace(
            friction_range=friction * one,
            added_mass_range=0.0 * one,
            com_offset_range=jnp.zeros((), jnp.float32),
            motor_strength_range=one,
            kp_scale_range=one,
            kd_scale_range=one,
            push_vel_xy=jnp.zeros((), jnp.float32),
            damping_range=0.0 * one,
            frictionloss_range=0.0 * one,
            armature_scale_range=one,
            contact_timeconst_range=NOMINAL_TIMECONST * one,
            torque_limit_scale_range=one,
            latency_probs=jnp.array([1.0, 0.0, 0.0], jnp.float32),
        )


NOMINAL_TIMECONST = 0.02  # s, MuJoCo's default solref[0], which the terrain geom keeps


@struct.dataclass
class DomainRand:
    """One env's sampled robot and ground (fixed for an episode).

    Attributes:
      friction: [] ground sliding friction.
      added_mass: [] kg added to the trunk.
      com_offset: [3] m added to the trunk centre of mass (body frame).
      motor_strength: [12] factor on each joint's torque.
      kp_scale, kd_scale: [] factors on the PD gains.
      damping: [12] N m s/rad joint damping. frictionloss: [12] N m joint friction loss.
      armature_scale: [12] factor on the joint armature.
      contact_timeconst: [] s solref time constant of the ground contact.
      torque_limit_scale: [12] factor on the torque limits.
      latency_steps: [] int32 control steps the applied action lags the policy's.
    """

    friction: jax.Array
    added_mass: jax.Array
    com_offset: jax.Array
    motor_strength: jax.Array
    kp_scale: jax.Array
    kd_scale: jax.Array
    damping: jax.Array
    frictionloss: jax.Array
    armature_scale: jax.Array
    contact_timeconst: jax.Array
    torque_limit_scale: jax.Array
    latency_steps: jax.Array

    def as_vector(self) -> jax.Array:
        """[69] friction, added mass, com offset (3), motor strength (12), kp and kd scale, joint
        damping (12), friction loss (12), armature scale (12), contact time constant, torque
        limit scale (12), latency steps: everything an episode draws, for the critic."""
        return jnp.concatenate(
            [
                self.friction[None],
                self.added_mass[None],
                self.com_offset,
                self.motor_strength,
                self.kp_scale[None],
                self.kd_scale[None],
                self.damping,
                self.frictionloss,
                self.armature_scale,
                self.contact_timeconst[None],
                self.torque_limit_scale,
                self.latency_steps.astype(jnp.float32)[None],
            ]
        )


DOMAIN_RAND_DIM = 69


def sample(key: jax.Array, p: RandomizationParams) -> DomainRand:
    """Draws one env's randomization from the ranges in `p`."""
    keys = jax.random.split(key, 6)

    def uniform(k, lo_hi, shape=()):
        return jax.random.uniform(k, shape, minval=lo_hi[0], maxval=lo_hi[1])

    com = p.com_offset_range * jax.random.uniform(keys[2], (3,), minval=-1.0, maxval=1.0)
    return DomainRand(
        friction=uniform(keys[0], p.friction_range),
        added_mass=uniform(keys[1], p.added_mass_range),
        com_offset=com,
        motor_strength=uniform(keys[3], p.motor_strength_range, (12,)),
        kp_scale=uniform(keys[4], p.kp_scale_range),
        kd_scale=uniform(keys[5], p.kd_scale_range),
        **_sample_joint_and_contact(key, p),
    )


def _sample_joint_and_contact(key: jax.Array, p: RandomizationParams) -> dict[str, jax.Array]:
    """The DomainRand fields of joints, contact, torque limits and latency."""
    # Keys of their own (fold_in with a tag no split index reaches), so the draws above stay
    # those of a model without these fields.
    keys = jax.random.split(jax.random.fold_in(key, 1_000_003), 6)

    def uniform(k, lo_hi, shape=()):
        return jax.random.uniform(k, shape, minval=lo_hi[0], maxval=lo_hi[1])

    return dict(
        damping=uniform(keys[0], p.damping_range, (12,)),
        frictionloss=uniform(keys[1], p.frictionloss_range, (12,)),
        armature_scale=uniform(keys[2], p.armature_scale_range, (12,)),
        contact_timeconst=uniform(keys[3], p.contact_timeconst_range),
        torque_limit_scale=uniform(keys[4], p.torque_limit_scale_range, (12,)),
        latency_steps=jax.random.choice(keys[5], MAX_LATENCY_STEPS + 1, p=p.latency_probs)
        .astype(jnp.int32),
    )


def apply_to_model(model: mjx.Model, dr: DomainRand, cfg: RandomizationConfig,
                   ids: go1.ModelIds) -> mjx.Model:
    """The mjx model of one env: shared fields, with this env's ground, trunk and joints.

    Only the fields whose static flag is on are replaced, so with every flag off the shared
    model is returned untouched.
    """
    terrain_geom, trunk_body, dofs = ids.terrain_geom, ids.trunk_body, np.asarray(ids.joint_qvel)
    fields = {}
    if cfg.friction:
        fields["geom_friction"] = model.geom_friction.at[terrain_geom, 0].set(dr.friction)
    if cfg.added_mass:
        fields["body_mass"] = model.body_mass.at[trunk_body].add(dr.added_mass)
    if cfg.com_offset:
        fields["body_ipos"] = model.body_ipos.at[trunk_body].add(dr.com_offset)
    if cfg.damping:
        fields["dof_damping"] = model.dof_damping.at[dofs].set(dr.damping)
    if cfg.frictionloss:
        fields["dof_frictionloss"] = model.dof_frictionloss.at[dofs].set(dr.frictionloss)
    if cfg.armature:
        fields["dof_armature"] = model.dof_armature.at[dofs].multiply(dr.armature_scale)
    if cfg.contact_softness:
        solref = model.geom_solref.at[terrain_geom, 0].set(dr.contact_timeconst)
        fields["geom_solref"] = solref
    if cfg.torque_limit:
        # Actuator i drives joint i (Unitree order, go1.xml), so rows line up with the scale.
        fields["actuator_ctrlrange"] = model.actuator_ctrlrange * dr.torque_limit_scale[:, None]
    return model.replace(**fields) if fields else model


def torque_limits(nominal: jax.Array, dr: DomainRand, cfg: RandomizationConfig) -> jax.Array:
    """[12] N m the PD torque is clipped to: the nominal limits, scaled when randomized."""
    return nominal * dr.torque_limit_scale if cfg.torque_limit else nominal


def delayed_action(action: jax.Array, last_action: jax.Array, last_last_action: jax.Array,
                   latency_steps: jax.Array) -> jax.Array:
    """[12] the action the motors get: the policy's of `latency_steps` (0-2) steps earlier.

    The env state's last two actions are the delay line; both are zero at a reset, so the
    first steps of an episode hold the default pose, as a robot does before its first command.
    """
    history = jnp.stack([action, last_action, last_last_action])
    return history[jnp.clip(latency_steps, 0, MAX_LATENCY_STEPS)]


def next_push_step(key: jax.Array, step: jax.Array, p: RandomizationParams, dt: float):
    """Control step of the next push: `step` plus U(push_interval_s) seconds."""
    wait = jax.random.uniform(key, (), minval=p.push_interval_s[0], maxval=p.push_interval_s[1])
    return step + jnp.maximum(jnp.round(wait / dt), 1.0).astype(jnp.int32)


def push_velocity(key: jax.Array, p: RandomizationParams) -> jax.Array:
    """[2] velocity U(-v, v) to add to the base's world x and y velocity."""
    return p.push_vel_xy * jax.random.uniform(key, (2,), minval=-1.0, maxval=1.0)
