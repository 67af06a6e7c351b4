"""Typed training configs: schema, experiment files, command-line overrides, sweeps.

The schema is the project's own frozen dataclasses (EnvConfig, PPOConfig, PPOHyper and a
terrain section mirroring TerrainConfig) wrapped in OmegaConf structured configs, so a
mistyped key or a value of the wrong type is caught before anything is built. Layers, last
wins: schema defaults <- `experiments/NAME.yaml` <- `key=value` overrides. Overrides use
Hydra's grammar; with `-m`, comma lists and `range()` sweeps expand to a cartesian product
of runs. `resolve(...)` returns plain frozen objects: nothing traced ever sees OmegaConf.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
from pathlib import Path
from typing import Any, Optional

from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from catwalk_jax import compile_cache as cache_lib
from catwalk_jax import terrain as terrain_lib
from catwalk_jax.go1 import env_types
from catwalk_jax.rl import distill as distill_lib
from catwalk_jax.rl import ppo_config
from catwalk_jax.rl import symmetry as symmetry_ppo
from catwalk_jax.training import config_numbers
from catwalk_jax.training import teacher as teacher_lib

PROJECT_DIR = Path(__file__).resolve().parents[2]
EXPERIMENTS_DIR = PROJECT_DIR / "experiments"


class ConfigError(ValueError):
    """A user mistake in the config or the command line; its message is one line."""


def _terrain_section_fields():
    fields = [("preset", str, dataclasses.field(default="flat"))]
    for f in dataclasses.fields(terrain_lib.TerrainConfig):
        fields.append((f.name, Optional[Any], dataclasses.field(default=None)))
    return fields


# preset name plus optional overrides of any TerrainConfig field (None: the preset's value).
TerrainSection = dataclasses.make_dataclass("TerrainSection", _terrain_section_fields())


@dataclasses.dataclass
class TrainConfig:
    """Everything one training run needs. Field docs are the CLI reference."""

    experiment: str = "none"  # name of the experiments/*.yaml file that was applied
    seed: int = 0
    num_seeds: int = 1  # >1: that many seeds vmapped in one process
    num_devices: int = 0  # data-parallel devices, envs split across them (0: all local ones)
    iterations: int = 100  # PPO iterations (train steps) in total
    chunk_iterations: int = 10  # train steps per jitted chunk: log/checkpoint granularity
    checkpoint_every: int = 100  # iterations between checkpoints (0: only at the end)
    export_every: int = 0  # iterations between policy.npz/learner/summary.json writes (0: end)
    time_limit_min: float = 0.0  # stop cleanly (checkpoint, export) after this long; 0: none
    out_dir: str = ""  # default: runs/<experiment>-<timestamp>
    resume: str = ""  # a run folder to continue from its last checkpoint
    init_from: str = ""  # a run folder whose learner/ a new run starts from, or a policy .npz
    # folder of JAX's persistent compile cache: a second run of the same static config loads
    # its compiled programs. Default: the folder JAX is set to (JAX_COMPILATION_CACHE_DIR), else
    # $XDG_CACHE_HOME/catwalk_jax/jax (~/.cache/...); empty or null: off. A machine's setting,
    # not a run's: a resumed run takes this default unless given again.
    compile_cache: str | None = dataclasses.field(default_factory=cache_lib.default_dir)
    progress: bool = True  # console progress bar
    tensorboard: bool = True
    evaluate: bool = False  # gait evaluation of the final policy (see evaluate.py)
    eval_episodes: int = 4
    eval_seconds: float = 10.0
    eval_shipped: bool = True  # also evaluate the policies shipped in catwalk_jax/policies
    # Choosing a policy by elegance (training/elegance.py, docs/elegance.md): every N
    # iterations a reduced scorecard of seed 0 on flat ground; the best check that tracks
    # well is kept as policy_elegant.npz.
    elegance_every: int = 0  # iterations between checks (0: off)
    elegance_episodes: int = 1  # episodes per scorecard command (5 commands)
    elegance_seconds: float = 6.0  # scored seconds per episode, after the settling second
    elegance_min_tracking: float = 0.9  # tracking term a check needs at every command
    env: env_types.EnvConfig = dataclasses.field(default_factory=env_types.EnvConfig)
    terrain: TerrainSection = dataclasses.field(default_factory=TerrainSection)  # type: ignore[valid-type]
    ppo: ppo_config.PPOConfig = dataclasses.field(default_factory=ppo_config.PPOConfig)
    hyper: ppo_config.PPOHyper = dataclasses.field(default_factory=ppo_config.PPOHyper)
    # DAgger distillation of a teacher policy file into the vision student instead of PPO
    # (dagger.py, experiment=vision_distill); null: PPO.
    distill: Optional[distill_lib.DistillConfig] = None


@dataclasses.dataclass(frozen=True)
class Resolved:
    """Plain, validated objects built from a TrainConfig."""

    train: TrainConfig
    env: env_types.EnvConfig
    terrain: terrain_lib.TerrainConfig
    ppo: ppo_config.PPOConfig
    hyper: ppo_config.PPOHyper
    distill: distill_lib.DistillConfig | None = None


def experiment_names() -> list[str]:
    return sorted(p.stem for p in EXPERIMENTS_DIR.glob("*.yaml"))


def _writable(node) -> None:
    """Frozen dataclasses make read-only nodes; overrides must be able to set them."""
    node._set_flag("readonly", None)
    if isinstance(node, DictConfig):
        for key in node.keys():
            child = node._get_node(key)
            if isinstance(child, (DictConfig, ListConfig)):
                _writable(child)


def _schema():
    schema = OmegaConf.structured(TrainConfig)
    _writable(schema)
    return schema


def _one_line(err: Exception) -> str:
    text = str(err).strip().splitlines()
    return text[0] if text else type(err).__name__


def compose(overrides: list[str], base: Any | None = None) -> Any:
    """Schema (or `base`, e.g. a saved run config) <- experiment file <- overrides."""
    cfg = _schema() if base is None else OmegaConf.merge(_schema(), base)
    rest = []
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"override {item!r} is not of the form key=value")
        if key == "experiment":
            path = EXPERIMENTS_DIR / f"{value}.yaml"
            if not path.is_file():
                raise ConfigError(
                    f"unknown experiment {value!r}; allowed: {', '.join(experiment_names())}"
                )
            try:
                cfg = OmegaConf.merge(cfg, OmegaConf.load(path), {"experiment": value})
            except OmegaConfBaseException as err:
                raise ConfigError(f"experiment {value!r}: {_one_line(err)}") from None
        else:
            rest.append(item)
    try:
        cfg = OmegaConf.merge(cfg, OmegaConf.from_dotlist(rest))
    except OmegaConfBaseException as err:
        key = getattr(err, "full_key", None)
        where = f" (key {key!r})" if key else ""
        raise ConfigError(f"bad override{where}: {_one_line(err)}") from None
    return cfg


def _tuples(value):
    """Lists from OmegaConf -> tuples, recursively, so static configs stay hashable."""
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        changes = {f.name: _tuples(getattr(value, f.name)) for f in dataclasses.fields(value)}
        return dataclasses.replace(value, **changes)
    return value


def resolve(cfg: Any) -> Resolved:
    """Validate and freeze a composed config. Raises ConfigError with a one-line message."""
    try:
        obj: TrainConfig = OmegaConf.to_object(cfg)
    except OmegaConfBaseException as err:
        raise ConfigError(_one_line(err)) from None
    try:  # type, finiteness, size and range of every number, before anything reads them
        config_numbers.check(obj)
    except config_numbers.NumberError as err:
        raise ConfigError(str(err)) from None
    obj.init_from = locate(obj.init_from)
    _check_compile_cache(obj.compile_cache)
    section = obj.terrain
    overrides = {f.name: _tuples(getattr(section, f.name))
                 for f in dataclasses.fields(terrain_lib.TerrainConfig)
                 if getattr(section, f.name) is not None}
    try:
        terrain_cfg = terrain_lib.preset(section.preset, **overrides)
        ppo_cfg = _section("ppo", _tuples(obj.ppo).validate)
        hyper = _section("hyper", obj.hyper.validate)
        symmetry_ppo.check(ppo_cfg, hyper)  # no symmetry options with the vision policy
        env_cfg = _tuples(obj.env)
        if hasattr(env_cfg, "validate"):
            env_cfg = env_cfg.validate()
        distill_cfg = _distill(obj, env_cfg, ppo_cfg)
    except (ValueError, TypeError) as err:
        raise ConfigError(_one_line(err)) from None
    return Resolved(train=obj, env=env_cfg, terrain=terrain_cfg, ppo=ppo_cfg, hyper=hyper,
                    distill=distill_cfg)


def _distill(obj: TrainConfig, env_cfg, ppo_cfg) -> distill_lib.DistillConfig | None:
    """The checked distillation section, or None for a PPO run: the student must be the
    vision actor, and the teacher a readable policy file that fits this env."""
    if obj.distill is None:
        return None
    cfg = dataclasses.replace(obj.distill, teacher=locate(obj.distill.teacher))
    cfg = _section("distill", cfg.validate)
    if ppo_cfg.vision is None:
        raise ValueError(f"distill: the student is the vision policy (ppo.vision), "
                         f"experiment={obj.experiment} trains the mlp actor; allowed: "
                         f"experiment=vision_distill or a config with ppo.vision")
    teacher_lib.read(cfg.teacher, env_cfg)
    return cfg


def _check_compile_cache(folder: str | None) -> None:
    """A cache folder given must be able to hold the cache. The default is not checked: on a
    machine whose home is read-only, training still runs (JAX warns at each entry it cannot
    write)."""
    if not folder or folder == cache_lib.default_dir():
        return
    why = cache_lib.problem(folder)
    if why:
        raise ConfigError(f"compile_cache={folder!r}: {why}; allowed: {cache_lib.ALLOWED}")


def _section(name: str, validate):
    """A section's own checks (relations between its fields), its key prefix on the message:
    those messages start with the field's bare name."""
    try:
        return validate()
    except ValueError as err:
        line = _one_line(err)
        raise ValueError(line if line.startswith(f"{name}.") else f"{name}.{line}") from None


def locate(path: str) -> str:
    """`path` itself, or, for a relative path missing from the current folder, the project's
    file of that name: experiment files name shipped policies (`catwalk_jax/policies/X.npz`)
    and must work from any folder."""
    if not path or os.path.isabs(path) or os.path.exists(path):
        return path
    candidate = PROJECT_DIR / path
    return str(candidate) if candidate.exists() else path


def expand_sweep(overrides: list[str]) -> list[list[str]]:
    """Hydra sweep grammar (`a=1,2 b=range(3)`) -> the cartesian product of plain overrides."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except Exception as err:  # hydra raises its own OverrideParseException
        raise ConfigError(f"bad override: {_one_line(err)}") from None
    choices = []
    for item in parsed:
        key = item.get_key_element()
        if item.is_sweep_override():
            values = list(item.sweep_string_iterator())
        else:
            values = [item.get_value_element_as_str()]
        choices.append([f"{key}={v}" for v in values])
    return [list(combo) for combo in itertools.product(*choices)]


def to_yaml(cfg: Any) -> str:
    return OmegaConf.to_yaml(cfg)


def load_run_config(run_dir: str) -> Any:
    path = os.path.join(run_dir, "config.yaml")
    if not os.path.isfile(path):
        raise ConfigError(f"resume={run_dir!r}: no config.yaml there (not a run folder)")
    try:
        return OmegaConf.merge(_schema(), OmegaConf.load(path))
    except Exception as err:
        raise ConfigError(f"resume={run_dir!r}: unreadable config.yaml: {_one_line(err)}") from None


# ---------------------------------------------------------------------------------------------
# --help: every key with its type, default and doc, generated from the schema dataclasses.

SECTIONS = (
    ("ppo", ppo_config.PPOConfig, "static PPO sizes and code paths (a change recompiles)"),
    ("hyper", ppo_config.PPOHyper, "traced hyperparameters (sweepable without a recompile)"),
    ("env", env_types.EnvConfig, "the Go1 env"),
    ("distill", distill_lib.DistillConfig, "DAgger teacher-student distillation "
     "(experiment=vision_distill; null: PPO)"),
)


def _first_sentence(text: str) -> str:
    head, dot, _ = text.partition(". ")
    return head + "." if dot else text


def _is_nested(cls: Any, f: dataclasses.Field) -> Any:
    """The dataclass type of a nested field (env.commands, ppo.vision), or None."""
    import typing

    hints = typing.get_type_hints(cls)
    kind = hints.get(f.name)
    for arg in (kind, *typing.get_args(kind)):
        if dataclasses.is_dataclass(arg):
            return arg
    return None


def _section_help(prefix: str, cls: type, about: str) -> list[str]:
    """Rows for scalar fields; nested dataclasses listed compactly as `prefix.name.*`."""
    from catwalk_jax import cli

    docs, rows, nested = cli.field_docs(cls), [], []
    for f in dataclasses.fields(cls):
        default, sub = cli.field_default(f), _is_nested(cls, f)
        if sub is not None:
            pairs = [(g.name, cli.field_default(g)) for g in dataclasses.fields(sub)]
            title = f"{prefix}.{f.name}.*" + (" (default null)" if default is None else "")
            nested.append(cli.compact(title, pairs))
        else:
            rows.append((f"{prefix}.{f.name}", cli.type_name(cls, f), cli.show(default),
                         _first_sentence(docs.get(f.name, ""))))  # fmt: skip
    return [f"{prefix}.*: {about}", cli.format_rows(rows), *nested]


def help_text() -> str:
    """train's key reference: top-level keys, then the ppo.*, hyper.*, env.* and terrain.*
    groups; nested groups on a few lines each."""
    from catwalk_jax import cli

    docs = cli.field_docs(TrainConfig)
    groups = {"env", "terrain", "ppo", "hyper", "distill"}
    top = [(f.name, cli.type_name(TrainConfig, f), cli.show(cli.field_default(f)),
            docs.get(f.name, "")) for f in dataclasses.fields(TrainConfig) if f.name not in groups]
    top[0] = (*top[0][:3], top[0][3] + "; one of: " + ", ".join(experiment_names()))
    i = next(i for i, row in enumerate(top) if row[0] == "compile_cache")  # a path: too wide
    top[i] = (*top[i][:2], "per-user", f"{top[i][3]} Here: {cache_lib.default_dir()}")
    parts = ["keys (key=value, OmegaConf/Hydra grammar: lists [a,b], null, true/false):",
             cli.format_rows(top), ""]
    for prefix, cls, about in SECTIONS:
        parts += [*_section_help(prefix, cls, about), ""]
    terrain_fields = [(f.name, f.default) for f in dataclasses.fields(terrain_lib.TerrainConfig)]
    parts += [
        "terrain.*: the terrain map: a preset plus any TerrainConfig field (null: the preset's)",
        cli.format_rows([("terrain.preset", "str", "flat",
                          "one of: " + ", ".join(terrain_lib.PRESETS))]),
        cli.compact("terrain.FIELD: TerrainConfig's defaults; a preset changes some (docs: "
                    "ground.draw --help)", terrain_fields),
    ]
    return "\n".join(parts)
