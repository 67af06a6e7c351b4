"""An exported policy file as JAX functions, to run inside the evaluation's jitted scan:
`load_policy` reads a policy.npz (through the numpy runtime's checks) into a `JaxPolicy` whose
arrays are jnp. The MLP is rebuilt with jnp (deterministic mean, the frozen normalizer applied
as in training: (obs - mean) / (std + eps)); a recurrent vision file ("vision_gru") runs its
CNN + GRU through vision/policy.py. An MLP reads `obs.policy` [48], or, a privileged-scan
file (`actor_input` "privileged_scan", obs_size 235), the prefix `obs.critic[..., :235]` it
was trained on: clean proprioception and height scan.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from catwalk_jax import networks as nets
from catwalk_jax.deploy import policy as deploy
from catwalk_jax.deploy import policy_format
from catwalk_jax.go1 import env_types
from catwalk_jax.vision import policy as rollout_vision

@dataclasses.dataclass(frozen=True)
class JaxPolicy:
    """An exported actor: `params` (a pytree of jnp arrays), its activation and metadata;
    `recurrent` describes a vision_gru actor (None: the MLP)."""

    params: dict[str, Any]
    activation: str
    meta: dict
    recurrent: rollout_vision.RecurrentActorSpec | None = None

    def act(self, obs: jax.Array) -> jax.Array:
        """Deterministic action [..., 12] from policy observations [..., 48] (MLP only)."""
        if self.recurrent is not None:
            raise TypeError("a recurrent policy needs its carry: use JaxPolicy.step")
        return actor_apply(self.activation, self.params, obs)

    def initial_carry(self, batch_shape: tuple[int, ...] = ()) -> Any:
        """The policy's state at an episode start (() for the MLP, GRU zeros [..., G])."""
        if self.recurrent is None:
            return ()
        return rollout_vision.initial_carry(self.recurrent, batch_shape)

    def step(self, carry: Any, obs) -> tuple[Any, jax.Array]:
        """(carry, Observation [...]) -> (carry, deterministic action [..., 12])."""
        return policy_step(self.activation, self.recurrent, self.params, carry, obs)


def policy_step(activation: str, recurrent: rollout_vision.RecurrentActorSpec | None,
                params: dict[str, Any], carry: Any, obs) -> tuple[Any, jax.Array]:
    """Either actor's step: the MLP reads its input (`mlp_input`) and keeps carry ()."""
    if recurrent is None:
        return carry, actor_apply(activation, params, mlp_input(params, obs))
    return rollout_vision.act(recurrent, params, carry, obs)


def mlp_input(params: dict[str, Any], obs) -> jax.Array:
    """What an MLP file reads from an env Observation: obs.policy [..., 48], or for a
    235-input (privileged-scan, checked by `load_policy`) file obs.critic[..., :235]. Chosen
    by the static input size of its normalizer."""
    size = params["obs_mean"].shape[-1]
    return obs.policy if size == obs.policy.shape[-1] else obs.critic[..., :size]


def actor_apply(activation: str, params: dict[str, Any], obs: jax.Array) -> jax.Array:
    """The exported MLP's mean: normalize (obs - mean) / (std + eps), hidden layers, linear out.

    obs [..., 48] -> action [..., 12]; `params` as `JaxPolicy.params`.
    """
    return nets.exported_mlp_mean(activation, params["w"], params["b"], params["obs_mean"],
                                  params["obs_std"], params["obs_eps"], obs)


def load_policy(path: str) -> JaxPolicy:
    """Read policy.npz (raises policy_format.PolicyFileError on a missing or bad file)."""
    pol = deploy.Policy.load(path)
    if isinstance(pol, deploy.VisionPolicy):
        return _load_vision_policy(path, pol)
    scan = policy_format.reads_height_scan(pol.meta)
    want = env_types.POLICY_DIM + (env_types.NUM_SCAN if scan else 0)
    if pol.obs_size != want or pol.weights[-1].shape[-1] != 12:
        raise policy_format.PolicyFileError(
            f"{path}: actor maps {pol.obs_size} -> {pol.weights[-1].shape[-1]}, the env needs "
            f"{want} -> 12 (actor_input {pol.meta.get('actor_input', 'policy')!r})"
        )
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    params = {
        "w": [f32(w) for w in pol.weights], "b": [f32(b) for b in pol.biases],
        "obs_mean": f32(pol.obs_mean), "obs_std": f32(pol.obs_std), "obs_eps": f32(pol.obs_eps),
    }  # fmt: skip
    return JaxPolicy(params=params, activation=pol.meta["activation"], meta=pol.meta)


def _load_vision_policy(path: str, pol: deploy.VisionPolicy) -> JaxPolicy:
    sizes = (pol.obs_size, pol.meta["action_size"])
    if sizes != (env_types.POLICY_DIM, 12):
        raise policy_format.PolicyFileError(f"{path}: actor maps {sizes[0]} -> {sizes[1]}, the env "
                                     f"needs {env_types.POLICY_DIM} -> 12")  # fmt: skip
    return JaxPolicy(params=rollout_vision.load_params(pol), activation=pol.meta["activation"],
                     meta=pol.meta, recurrent=rollout_vision.spec_from_meta(pol.meta))
