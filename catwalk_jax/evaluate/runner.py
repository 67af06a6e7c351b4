"""Gait evaluation of exported policies, side by side on one terrain: `EvalSettings` (what to
evaluate on), `evaluate` (rollouts per policy, metrics, the output folder) and `EvalResults`.

The command line is runner_cli.py (`python -m catwalk_jax.evaluate policy=... out=...`); the
outputs are written by report.py.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
import time
from typing import Any, Mapping, Sequence

import numpy as np

from catwalk_jax import cli, cli_paths, compile_cache
from catwalk_jax import terrain as terrain_lib

from catwalk_jax.evaluate.report import cmd_label, log, write_outputs
from catwalk_jax.go1 import build as env_build
from catwalk_jax.ground import tiles

DEFAULT_COMMANDS = ((1.0, 0.0, 0.0), (0.5, 0.0, 0.0), (0.5, 0.0, 0.5), (0.0, 0.5, 0.0))


class EvalError(ValueError):
    """A user mistake in the evaluation settings; its message is one line."""


@dataclasses.dataclass(frozen=True)
class EvalSettings:
    """What to evaluate on. Field comments are the CLI reference."""

    terrain: str = "flat"  # terrain preset (terrain.PRESETS)
    terrain_overrides: tuple[tuple[str, Any], ...] = ()  # TerrainConfig fields (or a dict)
    tile: str | None = None  # terrain type of the columns to use (None: every column)
    level: int | str = 0  # terrain level (row), or "max"
    episodes: int = 4
    seconds: float = 10.0
    commands: tuple[tuple[float, float, float], ...] = DEFAULT_COMMANDS  # (vx, vy, yaw rate)
    noise: bool = False
    dr: bool = False
    pushes: bool = False
    physics_dt: float | None = None  # physics step, s (None: the policy's, 0.004)
    video: bool = True
    warmup_s: float = 1.0  # gait metrics skip the first min(warmup_s, seconds / 2)
    video_seconds: float = 6.0
    sweep: bool = False  # success per (column type, level) over the whole preset
    sweep_levels: tuple[int, ...] | None = None  # default: 3 levels from easiest to hardest
    seed: int = 0

    def __post_init__(self):
        # Accept dicts and lists from Python callers; store hashable tuples.
        fix = {
            "terrain_overrides": tuple(dict(self.terrain_overrides).items()),
            "commands": tuple(tuple(float(v) for v in c) for c in self.commands),
            "sweep_levels": None if self.sweep_levels is None else tuple(self.sweep_levels),
        }
        for name, value in fix.items():
            object.__setattr__(self, name, value)

    def terrain_config(self) -> terrain_lib.TerrainConfig:
        try:
            return terrain_lib.preset(self.terrain, **dict(self.terrain_overrides))
        except (ValueError, TypeError) as err:
            raise EvalError(str(err).splitlines()[0]) from None

    def validate(self) -> "EvalSettings":
        """Raises EvalError on the first bad value; returns self."""
        if type(self.episodes) is not int or self.episodes < 1:
            raise EvalError(f"episodes={self.episodes!r} must be an integer >= 1")
        for name in ("seconds", "video_seconds"):
            if not 0 < getattr(self, name) < math.inf:  # inf would roll out forever
                raise EvalError(f"{name}={getattr(self, name)!r} must be a finite number > 0")
        if self.physics_dt is not None and not 0 < self.physics_dt < math.inf:
            raise EvalError(f"physics_dt={self.physics_dt!r} must be > 0 (and divide each "
                            "policy's control_dt)")
        if not 0 <= self.warmup_s < math.inf:
            raise EvalError(f"warmup_s={self.warmup_s!r} must be >= 0")
        if not self.commands or any(len(c) != 3 for c in self.commands):
            raise EvalError("commands must be a non-empty list of (vx, vy, yaw rate)")
        cfg = self.terrain_config()
        if self.tile is not None:
            if self.tile not in tiles.TERRAIN_TYPES:
                raise EvalError(f"unknown tile type {self.tile!r}; allowed: "
                                f"{', '.join(tiles.TERRAIN_TYPES)}")  # fmt: skip
            types = terrain_lib.column_names(cfg)
            if self.tile not in types:
                raise EvalError(f"tile {self.tile!r} is not in terrain {self.terrain!r} "
                                f"(its types: {', '.join(sorted(set(types)))})")  # fmt: skip
        self.level_index(cfg)
        for lv in self.sweep_levels or ():
            if not 0 <= lv < cfg.num_levels:
                raise EvalError(f"sweep level {lv} outside 0..{cfg.num_levels - 1}")
        return self

    def level_index(self, cfg: terrain_lib.TerrainConfig) -> int:
        top = cfg.num_levels - 1
        level = top if self.level == "max" else self.level
        if type(level) is not int or not 0 <= level <= top:
            raise EvalError(f"level={self.level!r} must be an integer in 0..{top} or 'max'")
        return level

    def num_steps(self, control_dt: float = 0.02) -> int:
        return max(1, round(self.seconds / control_dt))

    def warmup_steps(self, control_dt: float = 0.02) -> int:
        return round(min(self.warmup_s, self.seconds / 2) / control_dt)


@dataclasses.dataclass
class EvalResults:
    """What `evaluate` computed: `metrics` is the content of metrics.json."""

    settings: EvalSettings
    metrics: dict
    records: dict  # name -> gait_record.GaitRecord
    reports: dict  # name -> gait.GaitReport
    out_dir: pathlib.Path | None
    files: list[pathlib.Path]


# ---------------------------------------------------------------------------------------------
# Evaluation.


def policy_names(policies: Mapping[str, str] | Sequence[str] | str) -> dict[str, str]:
    """{name: path}; unnamed paths (or (None, path) pairs) are named after their run folder
    (`runs/x/policy.npz` -> x) or file stem, made unique with a suffix."""
    if isinstance(policies, Mapping):
        return {str(k): str(v) for k, v in policies.items()}
    items = [policies] if isinstance(policies, str) else list(policies)
    items = [(None, x) if isinstance(x, str) else tuple(x) for x in items]
    names: dict[str, str] = {}
    for given, path in items:
        p = pathlib.Path(path)
        base = given or (p.parent.name if p.stem == "policy" and p.parent.name else p.stem)
        name, k = base or "policy", 2
        while name in names:
            name, k = f"{base}_{k}", k + 1
        names[name] = str(path)
    return names


def _prepare_out(out_dir: str | os.PathLike, overwrite: bool) -> pathlib.Path:
    out = pathlib.Path(out_dir)
    try:  # a file in the way, a full folder, one that takes no file: before any rollout
        cli_paths.check_output_folder("out", str(out), overwrite)
    except cli.UsageError as err:
        raise EvalError(str(err)) from None
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise EvalError(f"cannot create out {str(out)!r}: {err.strerror or err}") from None
    return out


def _evaluate_policy(name, path, policy, env, settings, columns, level, terrain_cfg, key):
    """One policy's rollouts -> (trace, record, report, metrics entry)."""
    from catwalk_jax.evaluate import gait, gait_record, rollout

    n = settings.episodes
    cols = [columns[i % len(columns)] for i in range(n)]
    cmds = _episode_commands(settings)
    steps = settings.num_steps(env.cfg.control_dt)
    t0 = time.time()
    trace = rollout.run_episodes(env, policy, steps, key, np.asarray(cols), np.full(n, level),
                                 cmds)  # fmt: skip
    rollout_s = time.time() - t0
    record = rollout.to_gait_record(trace, env, settings.warmup_steps(env.cfg.control_dt))
    report = gait.compute_metrics(record)
    labels = [cmd_label(c) for c in cmds]
    per_cmd = {
        label: gait.json_safe(gait.compute_metrics(gait_record.select_episodes(
            record, [i for i in range(n) if labels[i] == label])).scalars)
        for label in dict.fromkeys(labels)
    }  # fmt: skip
    types = terrain_lib.column_names(terrain_cfg)
    entry = {
        "path": str(path), "network": policy.meta.get("network", "mlp"),
        "experiment": policy.meta.get("experiment"),
        "trained_terrain": policy.meta.get("terrain_preset"),
        "iterations": policy.meta.get("iterations"),
        "scalars": gait.json_safe(report.scalars), "ends": rollout.end_causes(trace),
        "by_type": rollout.group_stats(trace, [types[c] for c in cols], record.dt),
        "by_command": rollout.group_stats(trace, labels, record.dt), "per_command": per_cmd,
        "rollout_s": round(rollout_s, 2),
    }  # fmt: skip
    sc = report.scalars
    log(f"{name}: {n} episodes x {settings.seconds:g} s in {rollout_s:.1f} s "
         f"(the first also compiles); success {sc['success_rate']:.0%}, walk strides "
         f"{sc['gait_share_walk']:.0%}, pronk {sc['gait_share_pronk']:.0%}")  # fmt: skip
    return trace, record, report, entry


def _episode_commands(settings: EvalSettings) -> np.ndarray:
    """[episodes, 3]: command i mod len(commands) for episode i."""
    c = settings.commands
    return np.asarray([c[i % len(c)] for i in range(settings.episodes)], np.float32)


def evaluate(
    policies: Mapping[str, str] | Sequence[str] | str,
    out_dir: str | os.PathLike | None = None,
    *,
    overwrite: bool = False,
    settings: EvalSettings | None = None,
    **kwargs,
) -> EvalResults:
    """Evaluate policies side by side on one terrain; write the outputs to `out_dir`.

    Args:
      policies: {name: path to policy.npz}, or paths (named after their run folder).
      out_dir: folder for metrics.json, report.md, PNGs and MP4s (None: compute only).
      overwrite: allow a non-empty `out_dir` (files of the same name are replaced).
      settings: EvalSettings, or its fields as keyword arguments
        (`evaluate({"a": p}, "out", terrain="flat", episodes=4, seconds=10)`).
    Raises:
      EvalError: bad settings or a non-empty out_dir; policy_format.PolicyFileError: a bad policy
      file. Both before any folder is touched or anything is compiled.
    """
    import jax

    from catwalk_jax.evaluate import jax_policy, rollout

    try:
        settings = (settings or EvalSettings(**kwargs)).validate()
    except TypeError as err:
        raise EvalError(str(err).splitlines()[0]) from None
    names = policy_names(policies)
    if not names:
        raise EvalError("no policy given (policy=PATH)")
    loaded = {name: jax_policy.load_policy(str(path)) for name, path in names.items()}
    flags = (settings.seconds, settings.noise, settings.dr, settings.pushes, settings.physics_dt)
    configs = {}
    for name, policy in loaded.items():
        try:
            configs[name] = rollout.eval_env_config(rollout.env_config_from_meta(policy.meta),
                                                    *flags)
        except ValueError as err:
            raise EvalError(f"policy {name!r}: {str(err).splitlines()[0]}") from None
    out = _prepare_out(out_dir, overwrite) if out_dir is not None else None
    t_start = time.time()
    terrain_cfg = settings.terrain_config()
    level = settings.level_index(terrain_cfg)
    key_terrain, key_env, key_eval, key_sweep = jax.random.split(
        jax.random.PRNGKey(settings.seed), 4
    )
    terrain_map = terrain_lib.make_terrain(terrain_cfg, key_terrain)  # shared by all policies
    columns = rollout.select_columns(terrain_cfg, terrain_map, settings.tile)
    envs, records, reports, traces = {}, {}, {}, {}
    metrics: dict[str, Any] = {"settings": _settings_json(settings, terrain_cfg, level),
                               "policies": {}}  # fmt: skip
    built: dict[Any, Any] = {}  # one env per distinct evaluation EnvConfig
    log(f"{len(loaded)} policies x {settings.episodes} episodes x {settings.seconds:g} s; "
         "the first rollout compiles (about a minute on CPU) ...")  # fmt: skip
    for name, policy in loaded.items():
        cfg = configs[name]
        if cfg not in built:
            built[cfg] = env_build.make_env(cfg, terrain_cfg, key_env, terrain_map=terrain_map)
        env = envs[name] = built[cfg]
        # Every policy gets the same key: the same spawns, a paired comparison.
        traces[name], records[name], reports[name], entry = _evaluate_policy(
            name, names[name], policy, env, settings, columns, level, terrain_cfg, key_eval
        )
        if settings.sweep:
            entry["sweep"] = rollout.sweep(
                env, policy, terrain_cfg, settings.sweep_levels,
                settings.num_steps(env.cfg.control_dt), _episode_commands(settings), key_sweep,
            )  # fmt: skip
        metrics["policies"][name] = entry
    metrics["timing"] = {"rollouts_s": round(time.time() - t_start, 2)}
    files: list[pathlib.Path] = []
    if out is not None:
        files = write_outputs(out, metrics, records, reports, traces, envs, settings)
    return EvalResults(settings, metrics, records, reports, out, files)


def _settings_json(settings: EvalSettings, terrain_cfg, level: int) -> dict:
    d = dataclasses.asdict(settings)
    d["terrain_overrides"] = dict(settings.terrain_overrides)
    d["level"] = level
    d["commands"] = [list(c) for c in _episode_commands(settings)[: len(settings.commands)]]
    d["columns"] = list(terrain_lib.column_names(terrain_cfg))
    d["num_levels"] = terrain_cfg.num_levels
    return d


def enable_compile_cache() -> None:
    """Persistent XLA cache (the rollout compile is most of a short evaluation's time), in
    train's default folder (compile_cache.py)."""
    compile_cache.apply(compile_cache.default_dir())
