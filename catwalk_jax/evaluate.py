"""Gait evaluation of exported policies: metrics, plots, a report and videos in one folder.

    python -m catwalk_jax.evaluate policy=runs/shaped/policy.npz policy=base=runs/flat/policy.npz \
        terrain=flat episodes=4 seconds=10 out=outputs/eval_flat
    python -m catwalk_jax.evaluate policy=P terrain=vision_rough tile=rails level=5 out=D
    python -m catwalk_jax.evaluate policy=P terrain=blind_rough sweep=true video=false out=D

Keys (key=value; `policy` may repeat, as PATH or NAME=PATH):
  terrain=PRESET (flat)   tile=TYPE level=K|max (all columns, level 0)   terrain.FIELD=VALUE
  episodes=N (4)  seconds=S (10)  commands=vx:vy:wz,... (1:0:0,0.5:0:0,0.5:0:0.5,0:0.5:0)
  noise=, dr=, pushes= (false)  video=true  video_seconds=8  sweep=false  sweep_levels=0,4,9
  seed=0  out=DIR (outputs/eval-<time>)  overwrite=false
Episode i runs command i mod len(commands) on the i-th selected column (nearest the centre
first), facing +x. Noise, domain randomization and pushes are off unless switched on.

Writes metrics.json (per policy: gait scalars, falls by cause, per terrain type and per
command; the sweep's success per type and level), report.md (comparison table, pictures),
the PNGs (footfall and foot trajectories per policy; base height, symmetry, gait shares
shared) and NAME.mp4 per policy (episode 0, 480x360, 25 fps). Bad input: a one-line error
and exit code 2, before any folder is touched; a non-empty `out` needs overwrite=true.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import sys
import time
from typing import Any, Mapping, Sequence

import numpy as np

from catwalk_jax import deploy
from catwalk_jax import terrain as terrain_lib

EXIT_USAGE = 2
DEFAULT_COMMANDS = ((1.0, 0.0, 0.0), (0.5, 0.0, 0.0), (0.5, 0.0, 0.5), (0.0, 0.5, 0.0))
VIDEO_SIZE, VIDEO_EVERY = (480, 360), 2


class EvalError(ValueError):
    """A user mistake in the evaluation settings; its message is one line."""


@dataclasses.dataclass(frozen=True)
class EvalSettings:
    """What to evaluate on. Field comments are the CLI reference."""

    terrain: str = "flat"  # terrain preset (terrain.PRESETS)
    terrain_overrides: tuple[tuple[str, Any], ...] = ()  # TerrainConfig field overrides
    tile: str | None = None  # terrain type of the columns to use (None: every column)
    level: int | str = 0  # terrain level (row), or "max"
    episodes: int = 4
    seconds: float = 10.0
    commands: tuple[tuple[float, float, float], ...] = DEFAULT_COMMANDS  # (vx, vy, yaw rate)
    noise: bool = False
    dr: bool = False
    pushes: bool = False
    video: bool = True
    video_seconds: float = 8.0
    sweep: bool = False  # success per (column type, level) over the whole preset
    sweep_levels: tuple[int, ...] | None = None  # default: 3 levels from easiest to hardest
    seed: int = 0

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
            if not getattr(self, name) > 0:
                raise EvalError(f"{name}={getattr(self, name)!r} must be > 0")
        if not self.commands or any(len(c) != 3 for c in self.commands):
            raise EvalError("commands must be a non-empty list of (vx, vy, yaw rate)")
        cfg = self.terrain_config()
        if self.tile is not None:
            if self.tile not in terrain_lib.TERRAIN_TYPES:
                raise EvalError(f"unknown tile type {self.tile!r}; allowed: "
                                f"{', '.join(terrain_lib.TERRAIN_TYPES)}")  # fmt: skip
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

    @property
    def num_steps(self) -> int:
        return max(1, round(self.seconds / 0.02))


@dataclasses.dataclass
class EvalResults:
    """What `evaluate` computed: `metrics` is the content of metrics.json."""

    settings: EvalSettings
    metrics: dict
    records: dict  # name -> gait.GaitRecord
    reports: dict  # name -> gait.GaitReport
    out_dir: pathlib.Path | None
    files: list[pathlib.Path]


# ---------------------------------------------------------------------------------------------
# Evaluation.


def _policy_names(policies: Mapping[str, str] | Sequence[str] | str) -> dict[str, str]:
    if isinstance(policies, Mapping):
        return dict(policies)
    policies = [policies] if isinstance(policies, str) else list(policies)
    names: dict[str, str] = {}
    for path in policies:
        p = pathlib.Path(path)
        base = p.parent.name if p.stem == "policy" and p.parent.name else p.stem
        name, k = base or "policy", 2
        while name in names:
            name, k = f"{base}_{k}", k + 1
        names[name] = path
    return names


def _prepare_out(out_dir: str | os.PathLike, overwrite: bool) -> pathlib.Path:
    out = pathlib.Path(out_dir)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not overwrite)):
        raise EvalError(f"out {str(out)!r} exists and is not empty; pick another or pass "
                        f"overwrite=true")  # fmt: skip
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise EvalError(f"cannot create out {str(out)!r}: {err.strerror or err}") from None
    return out


def _log(message: str) -> None:
    print(f"[evaluate] {message}", file=sys.stderr, flush=True)


def _cmd_label(cmd) -> str:
    return "vx={:g} vy={:g} wz={:g}".format(*cmd)


def _subset(record, episodes: Sequence[int]):
    """The record restricted to the given episodes (axis 1)."""
    idx = np.asarray(episodes)
    fields = {f.name: np.asarray(getattr(record, f.name))[:, idx]
              for f in dataclasses.fields(record) if f.name not in ("mass", "dt")}  # fmt: skip
    mass = np.broadcast_to(np.asarray(record.mass), (record.shape[1],))[idx]
    return record.replace(mass=mass, **fields)


def _group_stats(fell: np.ndarray, alive: np.ndarray, groups: Sequence, dt: float) -> dict:
    """{group: episodes, falls, success_rate, survival_time_s} over the episodes of each group."""
    out = {}
    for g in dict.fromkeys(groups):
        sel = np.asarray([x == g for x in groups])
        falls = int(fell[:, sel].any(axis=0).sum())
        out[str(g)] = {"episodes": int(sel.sum()), "falls": falls,
                       "success_rate": 1.0 - falls / sel.sum(),
                       "survival_time_s": float(alive[:, sel].sum(axis=0).mean() * dt)}
    return out


def _evaluate_policy(name, path, policy, env, settings, columns, level, terrain_cfg, key):
    """One policy's rollouts -> (record, report, metrics entry, trace)."""
    from catwalk_jax import gait, rollout

    n = settings.episodes
    cols = np.asarray([columns[i % len(columns)] for i in range(n)])
    cmds = np.asarray([settings.commands[i % len(settings.commands)] for i in range(n)])
    t0 = time.time()
    trace = rollout.run_episodes(env, policy, settings.num_steps, key, cols, np.full(n, level),
                                 cmds)  # fmt: skip
    rollout_s = time.time() - t0
    record = rollout.to_gait_record(trace, env)
    report = gait.compute_metrics(record)
    types = terrain_lib.column_names(terrain_cfg)
    per_cmd = {}
    for cmd in dict.fromkeys(map(tuple, cmds.tolist())):
        sub = [i for i in range(n) if tuple(cmds[i]) == cmd]
        per_cmd[_cmd_label(cmd)] = gait.json_safe(gait.compute_metrics(_subset(record, sub)).scalars)
    alive, fell = np.asarray(record.alive), np.asarray(record.fell)
    entry = {
        "path": str(path), "experiment": policy.meta.get("experiment"),
        "trained_terrain": policy.meta.get("terrain_preset"),
        "iterations": policy.meta.get("iterations"),
        "scalars": gait.json_safe(report.scalars), "ends": rollout.end_causes(trace),
        "by_type": _group_stats(fell, alive, [types[c] for c in cols], record.dt),
        "per_command": per_cmd, "rollout_s (first call includes compile)": round(rollout_s, 2),
    }  # fmt: skip
    _log(f"{name}: {n} episodes x {settings.seconds:g} s in {rollout_s:.1f} s; success "
         f"{report.scalars['success_rate']:.0%}, walk {report.scalars['gait_share_walk']:.0%}, "
         f"pronk {report.scalars['gait_share_pronk']:.0%}")  # fmt: skip
    return record, report, entry, trace


def _sweep(policy, env, settings, terrain_cfg, terrain_map, key) -> list[dict]:
    """Success per (column type, level): `episodes` episodes each, reusing one compile."""
    from catwalk_jax import rollout

    levels = settings.sweep_levels
    if levels is None:
        levels = sorted({int(round(x)) for x in np.linspace(0, terrain_cfg.num_levels - 1, 3)})
    diff = terrain_lib.difficulties(terrain_cfg)
    rows = []
    n = settings.episodes
    for tile in dict.fromkeys(terrain_lib.column_names(terrain_cfg)):
        cols = rollout.select_columns(terrain_cfg, terrain_map, tile)
        for level in levels:
            key, sub = _split(key)
            c = np.asarray([cols[i % len(cols)] for i in range(n)])
            cmds = np.asarray([settings.commands[i % len(settings.commands)] for i in range(n)])
            trace = rollout.run_episodes(env, policy, settings.num_steps, sub, c,
                                         np.full(n, level), cmds)  # fmt: skip
            alive, fell, _ = rollout.episode_ends(trace)
            stats = _group_stats(fell, alive, [0] * n, env.cfg.control_dt)["0"]
            param = terrain_lib.PARAMETER_OF.get(tile)
            value = terrain_lib.defining_parameter(terrain_cfg, tile, diff[level]) if param else None
            rows.append({"type": tile, "level": int(level), "difficulty": float(diff[level]),
                         "parameter": param, "value": None if value is None else float(value),
                         **stats, "ends": rollout.end_causes(trace)})  # fmt: skip
    return rows


def _split(key):
    import jax

    key, sub = jax.random.split(key)
    return key, sub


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
      EvalError: bad settings or a non-empty out_dir; deploy.PolicyFileError: a bad policy
      file. Both before any folder is touched or anything is compiled.
    """
    import jax

    from catwalk_jax import rollout

    try:
        settings = (settings or EvalSettings(**kwargs)).validate()
    except TypeError as err:
        raise EvalError(str(err)) from None
    names = _policy_names(policies)
    if not names:
        raise EvalError("no policy given (policy=PATH)")
    loaded = {name: rollout.load_policy(str(path)) for name, path in names.items()}
    out = _prepare_out(out_dir, overwrite) if out_dir is not None else None
    t_start = time.time()
    terrain_cfg = settings.terrain_config()
    level = settings.level_index(terrain_cfg)
    key = jax.random.PRNGKey(settings.seed)
    key_terrain, key_env, key_eval, key_sweep = jax.random.split(key, 4)
    terrain_map = terrain_lib.make_terrain(terrain_cfg, key_terrain)
    columns = rollout.select_columns(terrain_cfg, terrain_map, settings.tile)
    envs, records, reports, traces = {}, {}, {}, {}
    metrics: dict[str, Any] = {"settings": _settings_json(settings, terrain_cfg, level),
                               "policies": {}}  # fmt: skip
    cache: dict[Any, Any] = {}  # one env per distinct evaluation EnvConfig
    for name, policy in loaded.items():
        cfg = rollout.eval_env_config(rollout.env_config_from_meta(policy.meta), settings.seconds,
                                      settings.noise, settings.dr, settings.pushes)  # fmt: skip
        if cfg not in cache:
            cache[cfg] = rollout.make_eval_env(
                policy.meta, terrain_cfg, key_env, settings.seconds, settings.noise,
                settings.dr, settings.pushes, terrain_map=terrain_map,
            )  # fmt: skip
        envs[name] = cache[cfg]
        if len(loaded) == 1 or name == next(iter(loaded)):
            _log(f"rollouts of {settings.episodes} episodes x {settings.num_steps} steps "
                 f"(the first call compiles, about a minute on CPU) ...")  # fmt: skip
        rec, rep, entry, trace = _evaluate_policy(name, names[name], policy, envs[name],
                                                  settings, columns, level, terrain_cfg,
                                                  key_eval)  # fmt: skip
        records[name], reports[name], traces[name] = rec, rep, trace
        metrics["policies"][name] = entry
        if settings.sweep:
            entry["sweep"] = _sweep(policy, envs[name], settings, terrain_cfg, terrain_map,
                                    key_sweep)  # fmt: skip
    metrics["timing"] = {"rollouts_s": round(time.time() - t_start, 2)}
    files: list[pathlib.Path] = []
    if out is not None:
        from catwalk_jax import eval_report

        files = eval_report.write_outputs(out, metrics, records, reports, traces, envs, settings)
    return EvalResults(settings, metrics, records, reports, out, files)


def _settings_json(settings: EvalSettings, terrain_cfg, level: int) -> dict:
    d = dataclasses.asdict(settings)
    d["terrain_overrides"] = dict(settings.terrain_overrides)
    d["level"] = level
    d["num_steps"] = settings.num_steps
    d["columns"] = list(terrain_lib.column_names(terrain_cfg))
    d["num_levels"] = terrain_cfg.num_levels
    return d


# ---------------------------------------------------------------------------------------------
# Command line.


def _bool(key: str, value: str) -> bool:
    v = value.strip().lower()
    if v in ("true", "1", "yes", "on"):
        return True
    if v in ("false", "0", "no", "off"):
        return False
    raise EvalError(f"{key}={value!r} must be true or false")


def _number(key: str, value: str, kind=float):
    try:
        return kind(value)
    except ValueError:
        raise EvalError(f"{key}={value!r} must be {'an integer' if kind is int else 'a number'}") from None


def _scalar(text: str) -> Any:
    """A terrain override value: YAML scalar or list (`0.1`, `true`, `[0.02, 0.06]`)."""
    import yaml

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        raise EvalError(f"cannot parse value {text!r}") from None
    return tuple(value) if isinstance(value, list) else value


def _commands(text: str) -> tuple[tuple[float, float, float], ...]:
    out = []
    for item in filter(None, text.split(",")):
        parts = item.split(":")
        if len(parts) != 3:
            raise EvalError(f"commands: {item!r} is not vx:vy:wz (e.g. commands=1:0:0,0.5:0:0.5)")
        out.append(tuple(_number("commands", p) for p in parts))
    return tuple(out)


_FIELDS = {f.name for f in dataclasses.fields(EvalSettings)} - {"terrain_overrides"}
_KEYS = sorted(_FIELDS | {"policy", "out", "overwrite"})


def parse_args(argv: Sequence[str]) -> tuple[dict[str, str], str | None, bool, EvalSettings]:
    """key=value arguments -> (policies, out dir, overwrite, settings). Raises EvalError."""
    policies: list[str] = []
    named: dict[str, str] = {}
    fields: dict[str, Any] = {}
    overrides: dict[str, Any] = {}
    out, overwrite = None, False
    for arg in argv:
        key, sep, value = arg.partition("=")
        if not sep:
            raise EvalError(f"argument {arg!r} is not key=value; keys: {', '.join(_KEYS)}")
        if key == "policy":
            name, sep, path = value.partition("=")
            if sep:
                named[name] = path
            else:
                policies.append(value)
        elif key.startswith("terrain."):
            overrides[key[len("terrain."):]] = _scalar(value)
        elif key in ("out", "out_dir"):
            out = value
        elif key == "overwrite":
            overwrite = _bool(key, value)
        elif key in ("noise", "dr", "pushes", "video", "sweep"):
            fields[key] = _bool(key, value)
        elif key in ("episodes", "seed"):
            fields[key] = _number(key, value, int)
        elif key in ("seconds", "video_seconds"):
            fields[key] = _number(key, value)
        elif key == "level":
            fields[key] = value if value == "max" else _number(key, value, int)
        elif key == "sweep_levels":
            fields[key] = tuple(_number(key, v, int) for v in value.split(",") if v)
        elif key == "commands":
            fields[key] = _commands(value)
        elif key in ("terrain", "tile"):
            fields[key] = value
        else:
            raise EvalError(f"unknown key {key!r}; keys: {', '.join(_KEYS)}, terrain.FIELD")
    all_policies = {**_policy_names(policies), **named}
    if not all_policies:
        raise EvalError("no policy given; pass policy=PATH (repeat for a comparison)")
    settings = EvalSettings(terrain_overrides=tuple(overrides.items()), **fields).validate()
    return all_policies, out, overwrite, settings


def _enable_compile_cache() -> None:
    """Persistent XLA cache (the rollout compile is most of a short evaluation's time)."""
    import jax

    if not jax.config.jax_compilation_cache_dir:
        cache = pathlib.Path(os.environ.get("XDG_CACHE_HOME", pathlib.Path.home() / ".cache"))
        jax.config.update("jax_compilation_cache_dir", str(cache / "catwalk_jax" / "jax"))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in argv):
        print(__doc__)
        return 0
    try:
        policies, out, overwrite, settings = parse_args(argv)
        out = out or os.path.join("outputs", time.strftime("eval-%Y%m%d-%H%M%S"))
        for path in policies.values():  # fail on a bad file before any import of JAX
            deploy.Policy.load(path)
        _enable_compile_cache()
        t0 = time.time()
        results = evaluate(policies, out, overwrite=overwrite, settings=settings)
    except (EvalError, deploy.PolicyFileError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    print(f"done: {results.out_dir} ({time.time() - t0:.1f} s): "
          + ", ".join(p.name for p in results.files if p.suffix in (".md", ".json")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
