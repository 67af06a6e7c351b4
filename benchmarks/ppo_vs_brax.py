"""Our PPO against brax 0.14.2's PPO on the same env, side by side, in one run.

    .venv/bin/python benchmarks/ppo_vs_brax.py [--num-envs 256] [--chunks 8] ...

The env is catwalk_jax's point-mass reaching task (control_tasks.py). Both learners see exactly
the same dynamics, resets and time limit: brax gets the task through a thin `brax.envs.Env`
adapter that vmaps our single-env functions (with our auto-reset, so every episode is resampled;
brax's own AutoResetWrapper would replay a cached first state) and reports truncation in
`state.info`. Hyperparameters are matched: rsl_rl's defaults, adaptive-KL learning rate, the same
batch and minibatch sizes, clipped value loss with coefficient 1, a raw (untanh'd) Gaussian with
learned state-independent log-std, observation normalization, asymmetric critic.

Differences that remain (each library's own design): brax initializes with lecun-uniform weights
(ours: orthogonal, 0.01-gain action head, so our first policy is a near-zero mean), normalizes
with (x - mu) / sigma (ours adds the paper's 1e-2 to sigma), masks truncated steps out of GAE
instead of bootstrapping V(final_obs), and recomputes values and GAE in every minibatch.

Both policies are scored by the same evaluator (deterministic mean action, fresh episodes,
return of one full episode) after every chunk of `--steps-per-chunk` PPO iterations. Steps/s
is env steps per second of training wall time, compile and evaluation excluded (brax's own
`training/sps`).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import brax_compat
import control_tasks as ct
import jax
import jax.numpy as jnp
import numpy as np

from catwalk_jax import networks as nets
from catwalk_jax import ppo
from catwalk_jax.rl import actor_critic, ppo_config


def make_evaluator(task: ct.Task, num_episodes: int = 256, seed: int = 123):
    """evaluate(act) -> mean return of one full episode per env; act(obs [N, ...]) -> [N, A]."""
    keys = jax.random.split(jax.random.PRNGKey(seed), num_episodes)

    def run(act):
        state = jax.vmap(task.reset)(keys)

        def body(carry, _):
            state, ret, alive = carry
            state = jax.vmap(task.step)(state, act(state.obs))
            ret = ret + alive * state.reward
            alive = alive * (1.0 - (state.terminated | state.truncated))
            return (state, ret, alive), None

        init = (state, jnp.zeros(num_episodes), jnp.ones(num_episodes))
        (_, ret, _), _ = jax.lax.scan(body, init, None, length=task.episode_length)
        return jnp.mean(ret)

    return run


def _config(args) -> ppo_config.PPOConfig:
    """The PPO sizes both learners share."""
    return ppo_config.PPOConfig(
        num_envs=args.num_envs,
        unroll_length=args.unroll_length,
        num_minibatches=args.num_minibatches,
        num_epochs=args.num_epochs,
        actor_hidden_sizes=args.hidden,
        critic_hidden_sizes=args.hidden,
    )


def run_ours(task, args, evaluate):
    config = _config(args)
    init, train_step = ppo.make_train_step(task.reset, task.step, config, task.action_size)
    policy = actor_critic.make_policy(config, nets.env_sizes(task.reset, task.action_size))
    score = jax.jit(lambda p, n: evaluate(lambda obs: policy(p, n, obs, None, True)))
    chunk = ppo.make_train_chunk(train_step, args.steps_per_chunk)

    state = init(jax.random.PRNGKey(args.seed))
    curve = [(0, float(score(state.params.actor, state.normalizer)))]
    t0 = time.perf_counter()
    chunk = chunk.lower(state).compile()
    compile_s = time.perf_counter() - t0
    sps = []
    for _ in range(args.chunks):
        t0 = time.perf_counter()
        state, _ = chunk(state)
        jax.block_until_ready(state)
        sps.append(args.steps_per_chunk * config.batch_size / (time.perf_counter() - t0))
        curve.append((int(state.env_steps), float(score(state.params.actor, state.normalizer))))
    return curve, sps, compile_s


def run_brax(task, args, evaluate):
    curve = []

    def policy_params_fn(step, make_policy, params):
        act = make_policy(params, deterministic=True)
        ret = jax.jit(lambda: evaluate(lambda obs: act(brax_compat.to_brax_obs(obs), None)[0]))()
        curve.append((int(step), float(ret)))

    config = _config(args)
    out = brax_compat.train_brax_ppo(
        task.reset, task.step, task.action_size, config, args.steps_per_chunk, args.chunks,
        episode_length=task.episode_length, seed=args.seed, policy_params_fn=policy_params_fn,
    )  # fmt: skip
    return curve, out["sps"], out["total_s"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--unroll-length", type=int, default=24)
    parser.add_argument("--num-minibatches", type=int, default=4)
    parser.add_argument("--num-epochs", type=int, default=5)
    parser.add_argument(
        "--hidden",
        type=lambda s: tuple(int(x) for x in s.split(",")),
        default=(64, 64),
        help="hidden sizes for actor and critic, e.g. 512,256,128",
    )
    parser.add_argument("--chunks", type=int, default=8)
    parser.add_argument("--steps-per-chunk", type=int, default=5, help="PPO iterations per point")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    task = ct.point_mass_task(episode_length=100)
    evaluate = make_evaluator(task)
    print(
        f"device {jax.devices()[0].platform}, jax {jax.__version__}; task {task.name}; "
        f"{args.num_envs} envs x {args.unroll_length} steps, {args.num_minibatches} minibatches, "
        f"{args.num_epochs} epochs, hidden {args.hidden}"
    )

    ours, our_sps, our_compile = run_ours(task, args, evaluate)
    theirs, brax_sps, brax_total = run_brax(task, args, evaluate)
    # Ours again after brax (same seed, same curve), so steps/s brackets brax's on a shared CPU.
    _, our_sps_after, _ = run_ours(task, args, evaluate)

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\n{'env steps':>10} | {'catwalk_jax return':>18} | {'brax return':>11}")
    brax_by_step = dict(theirs)
    for step, ret in ours:
        other = brax_by_step.get(step)
        print(f"{step:>10} | {ret:>18.2f} | {other if other is None else f'{other:11.2f}'}")
    runs = (("catwalk_jax", our_sps), ("brax", brax_sps), ("catwalk_jax", our_sps_after))
    for name, sps in runs:
        print(
            f"steps/s (training only, per chunk) {name:>11}: median {np.median(sps):9,.0f}  "
            f"best {np.max(sps):9,.0f}  over {len(sps)} chunks"
        )
    print(
        f"catwalk_jax compile {our_compile:.1f} s; brax whole run {brax_total:.1f} s; "
        f"1-min load average {load:.1f} on {os.cpu_count()} cores (shared machines are noisy)"
    )


if __name__ == "__main__":
    main()
