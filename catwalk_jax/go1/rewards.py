"""Reward terms of the paper's Table I, and six gait terms beyond it (weight 0 unless a config
sets one), as small pure functions of a `RewardInputs` record.

Convention (legged_gym's, which the paper's weights follow): the per-step reward is

    reward = sum_i w_i * r_i(inputs) * dt,        dt = control period (0.02 s)

with the table's weights `w_i` as written (tracking +4.5/+1.5, collision -10, ...). Over one
second of control the reward therefore adds up to `sum_i w_i * mean(r_i)`, independent of the
control rate. `env.py` logs each weighted term `w_i * r_i * dt` as `metrics["reward/<name>"]`;
the logged terms sum to the reward.

Every term reads only `RewardInputs`, so each can be checked on constructed values without
physics (tests/test_env.py does).

The gait terms name the elegance scorecard's figures (docs/elegance.md) directly, for the
policies the paper's minimal shaping leaves shuffling: `trot_contact` rewards the contact
pattern of a trot (the diagonal feet together, each pair apart; the contact-schedule idea of
walk-these-ways, Margolis & Agrawal 2022, without its clock), `airborne` penalises flight,
`short_swing` penalises swings shorter than a target (legged_gym's `feet_air_time`, one-sided
so that a leg held up earns nothing), `foot_impact` penalises the downward speed of a foot
about to land (quiet footfalls, Watanabe et al. 2025), `swing_height` penalises a swing apex
away from a target (MuJoCo Playground's `feet_clearance`), `landing_speed` penalises a descent
too fast for the foot's height (a time to contact below a minimum). All six are left/right and
fore/hind mirror-invariant, so symmetry augmentation stays exact.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class RewardInputs:
    """What the reward terms read, for one env and one control step.

    Attributes:
      lin_vel: [3] base linear velocity in the body frame, m/s.
      ang_vel: [3] base angular velocity in the body frame, rad/s.
      gravity: [3] unit gravity vector in the body frame ((0, 0, -1) when upright).
      command: [3] commanded vx, vy (body frame, m/s) and yaw rate (rad/s).
      joint_vel: [12] joint velocities after the step, rad/s.
      prev_joint_vel: [12] joint velocities before the step, rad/s.
      power: [12] mean over the physics substeps of |tau * qd| per joint, W.
      action: [12] the (clipped) action of this step.
      last_action: [12] the action of the previous step.
      last_last_action: [12] the action two steps back.
      base_height: [] base height above the terrain below, m.
      collisions: [] number of non-foot bodies touching the ground.
      foot_contact: [4] bool, feet in contact (leg order FR, FL, RR, RL).
      touchdown: [4] bool, first contact after a swing (contact filtered over two steps).
      swing_time: [4] s the foot was airborne, counting this step (read at a touchdown).
      foot_vel: [4, 3] foot velocity, world, m/s.
      foot_clearance: [4] foot sphere bottom above the ground below it, m.
      dt: [] control period, s.
    """

    lin_vel: jax.Array
    ang_vel: jax.Array
    gravity: jax.Array
    command: jax.Array
    joint_vel: jax.Array
    prev_joint_vel: jax.Array
    power: jax.Array
    action: jax.Array
    last_action: jax.Array
    last_last_action: jax.Array
    base_height: jax.Array
    collisions: jax.Array
    foot_contact: jax.Array
    touchdown: jax.Array
    swing_time: jax.Array
    foot_vel: jax.Array
    foot_clearance: jax.Array
    dt: jax.Array


@dataclasses.dataclass(frozen=True)
class RewardWeights:
    """Weights w_i of Table I (legged_gym convention: multiplied by dt in the env), then the
    gait terms, off by default so that the paper's configurations stay the paper's."""

    tracking_lin_vel: float = 4.5
    tracking_ang_vel: float = 1.5
    lin_vel_z: float = -0.5
    ang_vel_xy: float = -0.05
    orientation: float = -1.0
    joint_acc: float = -2.5e-7
    joint_power: float = -2e-5
    collision: float = -10.0
    action_rate: float = -0.01
    smoothness: float = -0.01
    base_height: float = -1.0
    trot_contact: float = 0.0
    airborne: float = 0.0
    short_swing: float = 0.0
    foot_impact: float = 0.0
    swing_height: float = 0.0
    landing_speed: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


@struct.dataclass
class RewardShape:
    """Shape constants of the terms (dynamic pytree leaves; floats or arrays).

    Attributes:
      tracking_sigma: kernel width: exp(-err^2 / 0.25) = exp(-4 err^2), Table I's kernel.
      base_height_target: m above the terrain below.
      swing_time_target: s, the shortest swing `short_swing` leaves unpenalised.
      impact_height: m, a descending airborne foot below this clearance counts as landing.
      swing_height_target: m, the swing apex `swing_height` asks for.
      landing_time: s, the shortest time to contact `landing_speed` leaves unpenalised.
    """

    tracking_sigma: jax.Array | float = 0.25
    base_height_target: jax.Array | float = 0.31
    swing_time_target: jax.Array | float = 0.2
    impact_height: jax.Array | float = 0.03
    swing_height_target: jax.Array | float = 0.06
    landing_time: jax.Array | float = 0.04


# Below this commanded speed (m/s, or rad/s of yaw) a gait term is off: standing still is no
# gait (legged_gym's threshold for `feet_air_time`).
MOVING_COMMAND = 0.1


def tracking_lin_vel(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Reward tracking of the commanded body-frame vx, vy.
    err = jnp.sum(jnp.square(x.command[:2] - x.lin_vel[:2]))
    return jnp.exp(-err / p.tracking_sigma)


def tracking_ang_vel(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Reward tracking of the commanded yaw rate.
    return jnp.exp(-jnp.square(x.command[2] - x.ang_vel[2]) / p.tracking_sigma)


def lin_vel_z(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Penalise vertical base velocity.
    return jnp.square(x.lin_vel[2])


def ang_vel_xy(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Penalise roll and pitch rates.
    return jnp.sum(jnp.square(x.ang_vel[:2]))


def orientation(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Penalise a non-level base (gravity off the body z axis).
    return jnp.sum(jnp.square(x.gravity[:2]))


def joint_acc(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Penalise joint accelerations, by finite difference over the control step.
    return jnp.sum(jnp.square((x.joint_vel - x.prev_joint_vel) / x.dt))


def joint_power(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Penalise mechanical power |tau * qd| of the applied torques.
    return jnp.sum(x.power)


def collision(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Penalise trunk, thigh and calf contact with the ground (count of bodies).
    return x.collisions


def action_rate(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Penalise the first difference of actions.
    return jnp.sum(jnp.square(x.action - x.last_action))


def smoothness(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Penalise the second difference of actions.
    return jnp.sum(jnp.square(x.action - 2.0 * x.last_action + x.last_last_action))


def base_height(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Penalise base height away from the target, above the terrain below.
    return jnp.square(x.base_height - p.base_height_target)


def _moving(x: RewardInputs) -> jax.Array:
    """1.0 where the command asks to move, else 0.0."""
    speed = jnp.maximum(jnp.linalg.norm(x.command[:2]), jnp.abs(x.command[2]))
    return (speed > MOVING_COMMAND).astype(jnp.float32)


def trot_contact(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Agreement of the diagonal pairs (FR-RL, FL-RR) minus that of the front/hind pairs and
    # the same-side pairs: 1 on a trot's two-foot stance, 0 with all four (or no) feet down,
    # -0.5 for pace and bound.
    c = x.foot_contact.astype(jnp.float32)
    agree = lambda i, j: 1.0 - jnp.abs(c[i] - c[j])
    diagonal = 0.5 * (agree(0, 3) + agree(1, 2))
    pairs = 0.5 * (agree(0, 1) + agree(2, 3))
    same_side = 0.5 * (agree(0, 2) + agree(1, 3))
    return _moving(x) * (diagonal - 0.5 * (pairs + same_side))


def airborne(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Penalise flight: no foot on the ground.
    return jnp.all(~x.foot_contact).astype(jnp.float32)


def short_swing(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Penalise, at each touchdown, how much shorter than the target the swing was (s).
    deficit = jnp.maximum(p.swing_time_target - x.swing_time, 0.0)
    return _moving(x) * jnp.sum(jnp.where(x.touchdown, deficit, 0.0))


def foot_impact(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Penalise the squared downward speed of airborne feet close to the ground.
    landing = ~x.foot_contact & (x.foot_clearance < p.impact_height)
    return jnp.sum(jnp.where(landing, jnp.square(jnp.minimum(x.foot_vel[:, 2], 0.0)), 0.0))


def swing_height(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Penalise the distance of swinging feet from the target clearance, weighted by how fast
    # they move forward (MuJoCo Playground's `feet_clearance`): the apex is what counts.
    speed = jnp.linalg.norm(x.foot_vel[:, :2], axis=-1)
    miss = jnp.abs(x.foot_clearance - p.swing_height_target) * speed
    return jnp.sum(jnp.where(x.foot_contact, 0.0, miss))


def landing_speed(x: RewardInputs, p: RewardShape) -> jax.Array:
    # Penalise, for airborne feet, the squared downward speed beyond clearance / landing_time:
    # a foot may fall fast high up but must slow down as it nears the ground (a time to contact
    # of at least landing_time, Lee's tau), where foot_impact taxes all speed below a height.
    allowed = jnp.maximum(x.foot_clearance, 0.0) / p.landing_time
    excess = jnp.maximum(-x.foot_vel[:, 2] - allowed, 0.0)
    return jnp.sum(jnp.where(x.foot_contact, 0.0, jnp.square(excess)))


TermFn = Callable[[RewardInputs, "RewardShape"], jax.Array]

TERMS: dict[str, TermFn] = {
    "tracking_lin_vel": tracking_lin_vel,
    "tracking_ang_vel": tracking_ang_vel,
    "lin_vel_z": lin_vel_z,
    "ang_vel_xy": ang_vel_xy,
    "orientation": orientation,
    "joint_acc": joint_acc,
    "joint_power": joint_power,
    "collision": collision,
    "action_rate": action_rate,
    "smoothness": smoothness,
    "base_height": base_height,
    "trot_contact": trot_contact,
    "airborne": airborne,
    "short_swing": short_swing,
    "foot_impact": foot_impact,
    "swing_height": swing_height,
    "landing_speed": landing_speed,
}
assert set(TERMS) == set(RewardWeights().as_dict()), "every weight needs a term and vice versa"


def compute(
    x: RewardInputs, weights: dict[str, jax.Array], shape: RewardShape
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Weighted reward of one step and its terms.

    Args:
      x: the step's inputs.
      weights: name -> w_i (dynamic leaves; a missing name counts as weight 0).
      shape: the terms' shape constants.

    Returns:
      (reward [], {name: w_i * r_i * dt}) with reward the sum of the terms.
    """
    terms = {
        name: weights[name] * fn(x, shape) * x.dt for name, fn in TERMS.items() if name in weights
    }
    total = sum(terms.values(), jnp.zeros(()))
    return total, terms
