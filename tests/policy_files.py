"""Test helpers: policy files of random actors, run folders with random checkpoints, and
copies of a policy file with its header or arrays changed (bad-input tests)."""

import json
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np

from catwalk_jax import networks as nets
from catwalk_jax import ppo
from catwalk_jax.deploy import policy_file
from catwalk_jax.go1 import env_types
from catwalk_jax.rl import normalization as norm
from catwalk_jax.rl import ppo_config
from catwalk_jax.rl.contract import Observation
from catwalk_jax.training import checkpoint as ckpt
from catwalk_jax.training import config as config_lib
from catwalk_jax.training import trainer as trainer_lib

OBS, CRITIC, ACT = 48, 235, 12


def actor_and_stats(ppo_cfg: ppo_config.PPOConfig, seed: int = 0, perturb: float = 0.1):
    """Actor params perturbed away from the near-zero init, and nontrivial normalizer stats."""
    actor = nets.make_mlp_actor(ACT, ppo_cfg.actor_hidden_sizes, ppo_cfg.activation,
                                std_mode=ppo_cfg.std_mode)  # fmt: skip
    key_init, key_noise, key_mean, key_var = jax.random.split(jax.random.key(seed), 4)
    obs = Observation(jnp.zeros(OBS), jnp.zeros(CRITIC), jnp.zeros((0,)))
    params = actor.init(key_init, obs)
    leaves, tree = jax.tree.flatten(params)
    keys = jax.random.split(key_noise, len(leaves))
    leaves = [x + perturb * jax.random.normal(k, x.shape) for x, k in zip(leaves, keys)]
    params = jax.tree.unflatten(tree, leaves)
    stats = norm.RunningStats(
        mean=2.0 * jax.random.normal(key_mean, (OBS,)),
        var=jax.random.uniform(key_var, (OBS,), minval=0.01, maxval=9.0).at[5].set(0.0),
        count=jnp.asarray(1000, jnp.int32),
    )  # a zero-variance feature too: sigma + eps keeps it finite
    return params, stats


def export_random(tmp_path, ppo_cfg, env_cfg=None, name="policy.npz", extra=None, perturb=0.1):
    params, stats = actor_and_stats(ppo_cfg, perturb=perturb)
    path = str(tmp_path / name)
    meta = policy_file.export_policy(path, params, stats, env_cfg or env_types.EnvConfig(), ppo_cfg,
                                extra)  # fmt: skip
    return path, meta, params, stats


def params_only_state(params, normalizer) -> ppo.TrainState:
    """A TrainState holding only what a warm start reads and writes (no envs, no optimiser)."""
    return ppo.TrainState(params=params, opt_state=None, normalizer=normalizer, env_state=None,
                          policy_carry=None, episode_return=None, episode_length=None, key=None,
                          iteration=None, env_steps=None, hyper=None)  # fmt: skip


def resolved_stub(ppo_cfg, env_cfg=None, num_seeds=1) -> SimpleNamespace:
    """The parts of a config.Resolved that warm_start.read_policy_file reads."""
    return SimpleNamespace(ppo=ppo_cfg, env=env_cfg or env_types.EnvConfig(),
                           train=SimpleNamespace(num_seeds=num_seeds))  # fmt: skip


def random_run_dir(root, overrides: list[str], step: int, seed: int = 0):
    """A run folder as a GPU run comes back (config.yaml + an orbax checkpoint at `step`) of
    the config `overrides`, its floats random (non-init) values. Returns (trainer, state)."""
    raw = config_lib.compose(overrides)
    resolved = config_lib.resolve(raw)
    trainer = trainer_lib.build(resolved)
    abstract = jax.eval_shape(trainer.init, jax.random.PRNGKey(resolved.train.seed))
    rng = np.random.default_rng(seed)
    state = jax.tree.map(lambda x: rng.normal(size=x.shape).astype(x.dtype)
                         if np.issubdtype(x.dtype, np.floating) else np.zeros(x.shape, x.dtype),
                         abstract)  # fmt: skip
    state = state.replace(iteration=np.asarray(step, np.int32))
    ckpt.save(str(root / "checkpoints"), step, state, {"experiment": resolved.train.experiment})
    (root / "config.yaml").write_text(config_lib.to_yaml(raw))
    return trainer, state


def rewrite_policy(src, dst, meta_change=None, drop=(), arrays_change=None) -> str:
    """Copy policy file `src` to `dst` without the arrays in `drop`, the header dict passed
    through `meta_change(meta)` and the array dict through `arrays_change(arrays)` (in place)."""
    with np.load(src) as f:
        arrays = {k: f[k] for k in f.files if k not in drop}
    if meta_change is not None:
        meta = json.loads(arrays["meta"].tobytes().decode())
        meta_change(meta)
        arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    if arrays_change is not None:
        arrays_change(arrays)
    np.savez(dst, **arrays)
    return str(dst)
