"""Go1 env throughput: env steps/s of a jitted lax.scan of vmapped env steps, random actions.

    python benchmarks/env_bench.py [--batch-sizes 1 64 256] [--terrain flat blind_rough]
        [--steps 50] [--breakdown-batch 256] [--full-terrain]

Per terrain and batch size it prints the compile time (trace + XLA) apart from the run time
(best of 5 runs of the compiled scan). Then, at one batch size, a cost breakdown of the
step's parts, each timed alone as a scan of the same length over the same batch:
  physics+PD      the 5 mjx.step substeps with the PD law recomputed at each (the env's loop)
  physics, torque held  the same substeps with the torque held from the first substep
  height queries  elevation scan (187 points) + foot and body-point height_at (35 points)
  reset path      building a fresh episode (done every step for every env, then selected)
The differences tell what the PD loop and the height queries add to a step.

By default a small version of each terrain preset is used (2 levels, 4 columns, 8 m tiles) so
that the CPU run stays short; --full-terrain uses the preset as is.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
from benchtools import timed

from catwalk_jax import env as go1_env
from catwalk_jax import terrain as terrain_lib
from catwalk_jax._mjx import mjx
from catwalk_jax.go1 import build as env_build
from catwalk_jax.go1 import env_types, episode, sensing

_RESET_ONE = jax.jit(go1_env.reset)  # compiled once per env, not once per batch size


def _initial(env, batch: int):
    keys = jax.random.split(jax.random.key(1), batch)
    states = [_RESET_ONE(env.params, k) for k in keys]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *states)


def env_rollout(steps: int):
    step = jax.vmap(go1_env.step, in_axes=(None, 0, 0))

    def run(params, state, key):
        def body(state, key):
            action = jax.random.normal(key, state.last_action.shape)
            state = step(params, state, action)
            return state, state.reward.mean()

        return jax.lax.scan(body, state, jax.random.split(key, steps))

    return run


def physics_rollout(steps: int, recompute_pd: bool):
    """The env's substep loop alone (same model randomization and PD law)."""

    def one(params, state, action):
        model = go1_env.dr_lib.apply_to_model(
            params.model, state.rand, params.static.cfg.randomization, params.static.ids
        )
        if recompute_pd:
            data, _, _ = go1_env._physics(params, model, state.data, action, state.rand)
            return data
        target = params.default_pose + params.action_scale * action
        q, qd = state.data.qpos[7:19], state.data.qvel[6:18]
        tau = jnp.clip(
            params.kp * (target - q) - params.kd * qd, -params.torque_limits, params.torque_limits
        )
        data = state.data.replace(ctrl=tau)
        return jax.lax.fori_loop(0, params.static.n_substeps, lambda _, d: mjx.step(model, d), data)

    batched = jax.vmap(one, in_axes=(None, 0, 0))

    def run(params, state, key):
        def body(state, key):
            action = 0.3 * jax.random.normal(key, state.last_action.shape)
            return state.replace(data=batched(params, state, action)), None

        return jax.lax.scan(body, state, jax.random.split(key, steps))

    return run


def queries_rollout(steps: int):
    def one(params, state):
        data = state.data
        yaw = sensing.quat_to_rpy(data.qpos[3:7])[2]
        scan = terrain_lib.elevation_scan(params.terrain, data.qpos[:3], yaw)
        feet = terrain_lib.height_at(params.terrain, data.site_xpos[:4, :2])
        bodies = go1_env.body_contacts(params, data.xpos, data.xmat)
        return scan.sum() + feet.sum() + bodies.sum()

    batched = jax.vmap(one, in_axes=(None, 0))

    def run(params, state, key):
        def body(state, _):
            data = state.data.replace(qpos=state.data.qpos.at[:, 0].add(0.01))
            return state.replace(data=data), batched(params, state).sum()

        return jax.lax.scan(body, state, None, length=steps)

    return run


def reset_rollout(steps: int, forward: bool):
    def one(params, state, key):
        return episode.new_episode(params, key, state.level, state.column, forward=forward)

    batched = jax.vmap(one, in_axes=(None, 0, 0))

    def run(params, state, key):
        def body(state, key):
            keys = jax.random.split(key, state.level.shape[0])
            return batched(params, state, keys), None

        return jax.lax.scan(body, state, jax.random.split(key, steps))

    return run


def make(terrain: str, full: bool):
    overrides = {} if full else {"num_levels": 2, "num_cols": 4, "border": 2.0}
    tcfg = terrain_lib.preset(terrain, **overrides)
    return env_build.make_env(env_types.EnvConfig(), tcfg, jax.random.key(0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 64, 256])
    parser.add_argument("--terrain", nargs="*", default=["flat", "blind_rough"])
    parser.add_argument("--steps", type=int, default=50, help="control steps per scan")
    parser.add_argument("--breakdown-batch", type=int, default=256, help="0 to skip")
    parser.add_argument("--breakdown-terrain", default="blind_rough")
    parser.add_argument("--full-terrain", action="store_true")
    args = parser.parse_args()
    print(
        f"device: {jax.devices()[0].device_kind} ({jax.default_backend()}), jax {jax.__version__}"
    )
    key = jax.random.key(2)
    for terrain in args.terrain:
        env = make(terrain, args.full_terrain)
        print(
            f"terrain {terrain}: heightfield {env.hfield.nrow}x{env.hfield.ncol} "
            f"cell {env.hfield.cell_size} m"
        )
        for batch in args.batch_sizes:
            state = _initial(env, batch)
            c, r = timed(env_rollout(args.steps), env.params, state, key)
            print(
                f"  batch {batch:>6}: compile {c:6.1f} s | {batch * args.steps / r:>11,.0f} "
                f"env steps/s ({1e3 * r / args.steps:.2f} ms per step)"
            )
    if args.breakdown_batch:
        b, n = args.breakdown_batch, args.steps
        env = make(args.breakdown_terrain, args.full_terrain)
        state = _initial(env, b)
        print(f"breakdown, {args.breakdown_terrain}, batch {b} (ms per control step):")
        parts = [
            ("full env step", env_rollout(n)),
            ("physics+PD (5 substeps)", physics_rollout(n, True)),
            ("physics, torque held", physics_rollout(n, False)),
            ("height queries", queries_rollout(n)),
            ("reset path (no forward)", reset_rollout(n, False)),
            ("reset path (mjx.forward)", reset_rollout(n, True)),
        ]
        for name, fn in parts:
            c, r = timed(fn, env.params, state, key)
            print(f"  {name:<26} {1e3 * r / n:8.3f} ms   (compile {c:5.1f} s)")


if __name__ == "__main__":
    main()
