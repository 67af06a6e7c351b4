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
import functools
import os
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax
import jax.numpy as jnp
import numpy as np


def _install_device_put_replicated_shim() -> None:
    """brax 0.14.2 calls jax.device_put_replicated, which current JAX removed."""
    if hasattr(jax, "device_put_replicated"):
        return

    def device_put_replicated(x, devices):
        mesh = jax.sharding.Mesh(np.array(devices), ("i",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("i"))
        stack = lambda a: jnp.stack([jnp.asarray(a)] * len(devices))
        return jax.tree.map(lambda a: jax.device_put(stack(a), sharding), x)

    jax.device_put_replicated = device_put_replicated


_install_device_put_replicated_shim()

import flax.linen as nn
from brax.envs.base import Env as BraxEnv
from brax.envs.base import State as BraxState
from brax.training.agents.ppo import networks as brax_networks
from brax.training.agents.ppo import train as brax_ppo

from catwalk_jax import control_tasks as ct
from catwalk_jax import ppo


class TaskAsBraxEnv(BraxEnv):
    """A batched brax view of a control task (use with ppo.train(..., wrap_env=False))."""

    def __init__(self, task: ct.Task):
        self._task = task
        self._sizes = ppo.env_sizes(task.reset, task.action_size)

    @staticmethod
    def _obs(obs):
        return {"state": obs.policy, "privileged_state": obs.critic}

    def reset(self, rng: jax.Array) -> BraxState:
        inner = jax.vmap(self._task.reset)(rng)
        zeros = jnp.zeros(rng.shape[:-1])
        info = {
            "truncation": zeros,
            "episode_done": zeros,
            "steps": zeros,
            "episode_metrics": {"sum_reward": zeros, "length": zeros},
        }
        return BraxState(inner, self._obs(inner.obs), zeros, zeros, dict(inner.metrics), info)

    def step(self, state: BraxState, action: jax.Array) -> BraxState:
        inner = jax.vmap(self._task.step)(state.pipeline_state, action)
        done = (inner.terminated | inner.truncated).astype(jnp.float32)
        prev = state.info["episode_metrics"]
        keep = 1.0 - state.info["episode_done"]
        info = {
            "truncation": inner.truncated.astype(jnp.float32),
            "episode_done": done,
            "steps": inner.time.astype(jnp.float32),
            "episode_metrics": {
                "sum_reward": prev["sum_reward"] * keep + inner.reward,
                "length": prev["length"] * keep + 1.0,
            },
        }
        return BraxState(inner, self._obs(inner.obs), inner.reward, done, dict(inner.metrics), info)

    @property
    def observation_size(self):
        return {"state": (self._sizes.policy,), "privileged_state": (self._sizes.critic,)}

    @property
    def action_size(self) -> int:
        return self._task.action_size

    @property
    def backend(self) -> str:
        return "jax"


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


def run_ours(task, args, evaluate):
    config = ppo.PPOConfig(
        num_envs=args.num_envs,
        unroll_length=args.unroll_length,
        num_minibatches=args.num_minibatches,
        num_epochs=args.num_epochs,
        actor_hidden_sizes=args.hidden,
        critic_hidden_sizes=args.hidden,
    )
    init, train_step = ppo.make_train_step(task.reset, task.step, config, task.action_size)
    policy = ppo.make_policy(config, ppo.env_sizes(task.reset, task.action_size))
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
    env = TaskAsBraxEnv(task)
    network_factory = functools.partial(
        brax_networks.make_ppo_networks,
        policy_hidden_layer_sizes=args.hidden,
        value_hidden_layer_sizes=args.hidden,
        activation=nn.elu,
        distribution_type="normal",
        noise_std_type="log",
        init_noise_std=1.0,
        policy_obs_key="state",
        value_obs_key="privileged_state",
    )
    to_brax_obs = TaskAsBraxEnv._obs
    curve, sps = [], []

    def policy_params_fn(step, make_policy, params):
        act = make_policy(params, deterministic=True)
        ret = jax.jit(lambda: evaluate(lambda obs: act(to_brax_obs(obs), None)[0]))()
        curve.append((int(step), float(ret)))

    def progress_fn(step, metrics):
        if "training/sps" in metrics:
            sps.append(float(metrics["training/sps"]))

    batch = args.num_envs * args.unroll_length
    t0 = time.perf_counter()
    brax_ppo.train(
        environment=env,
        wrap_env=False,
        episode_length=task.episode_length,
        num_timesteps=args.chunks * args.steps_per_chunk * batch,
        num_evals=args.chunks + 1,
        run_evals=False,
        num_envs=args.num_envs,
        unroll_length=args.unroll_length,
        batch_size=args.num_envs // args.num_minibatches,
        num_minibatches=args.num_minibatches,
        num_updates_per_batch=args.num_epochs,
        learning_rate=1e-3,
        learning_rate_schedule="ADAPTIVE_KL",
        desired_kl=0.01,
        entropy_cost=0.01,
        discounting=0.99,
        gae_lambda=0.95,
        clipping_epsilon=0.2,
        clipping_epsilon_value=0.2,
        vf_loss_coefficient=2.0,  # brax halves it: 1.0 as ours
        max_grad_norm=1.0,
        normalize_observations=True,
        normalize_advantage=True,
        network_factory=network_factory,
        seed=args.seed,
        policy_params_fn=policy_params_fn,
        progress_fn=progress_fn,
    )
    total_s = time.perf_counter() - t0
    # The first training epoch includes compilation: drop it.
    return curve, sps[1:] if len(sps) > 1 else sps, total_s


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
