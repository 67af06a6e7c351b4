"""Carry a policy's training from one run into a new one: `train ... init_from=RUN_DIR`.

A full checkpoint (checkpoint.py) holds the env state too, which at thousands of envs is too
big to move between machines. The learner, the part of a TrainState that is about the policy
(parameters, optimiser state, observation normalizer), is a few MB. Every run saves it in
`learner/` wherever it exports `policy.npz` (at the end and every `export_every`), so a run
cut short on one GPU lease can go on on the next: a new run starts with these parameters,
optimiser moments and normalizer, and with fresh envs (curriculum levels from the start),
keys, counters and the new config's hyperparameters (its learning rate included).
"""

from __future__ import annotations

import os

import jax

from catwalk_jax import checkpoint as ckpt
from catwalk_jax import ppo

LEARNER_DIR = "learner"


def learner_part(state: ppo.TrainState) -> ppo.TrainState:
    """`state` without its per-env fields (they become None, so no leaves)."""
    return state.replace(env_state=None, policy_carry=None, episode_return=None,
                         episode_length=None)


def save(run_dir: str, iteration: int, host_state: ppo.TrainState, meta: dict) -> None:
    """Save `learner_part(host_state)`; a state already stripped is saved as it is."""
    ckpt.save(os.path.join(run_dir, LEARNER_DIR), iteration, learner_part(host_state), meta)


def has_learner(run_dir: str) -> bool:
    return ckpt.latest_step(os.path.join(run_dir, LEARNER_DIR)) is not None


def restore(run_dir: str, abstract_state: ppo.TrainState) -> ppo.TrainState:
    """The learner of `run_dir`'s last export, shaped like `learner_part(abstract_state)`.
    Raises CheckpointError (one line) when it is missing or from other network sizes."""
    abstract = jax.eval_shape(learner_part, abstract_state)
    _, learned = ckpt.restore(os.path.join(run_dir, LEARNER_DIR), abstract)
    return learned


def merge(fresh: ppo.TrainState, learned: ppo.TrainState) -> ppo.TrainState:
    """`fresh` (a new run's initial state) with `learned`'s parameters, optimiser moments and
    normalizer. The learning rate stays the new run's: its config may retune it."""
    opt_state = learned.opt_state._replace(hyperparams=fresh.opt_state.hyperparams)
    return fresh.replace(params=learned.params, opt_state=opt_state,
                         normalizer=learned.normalizer)
