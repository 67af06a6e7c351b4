"""train's compile_cache key: the folder JAX's persistent cache writes to, the default that keeps
a folder set outside, the switch in a process that compiled already, and refused values.

No test here compiles a training run: train.main runs up to the run with trainer.train replaced,
and the cache's effect is shown on tiny programs (docs/results.md has a real run's figures)."""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import pytest

from catwalk_jax import compile_cache, train
from catwalk_jax.training import config as config_lib


@pytest.fixture
def suite_cache():
    """The suite's cache folder (conftest.py sets it, as JAX_COMPILATION_CACHE_DIR would) and
    threshold, put back after the test."""
    folder = jax.config.jax_compilation_cache_dir
    threshold = jax.config.jax_persistent_cache_min_compile_time_secs
    yield folder
    compile_cache.apply(folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", threshold)


@pytest.fixture
def cache_at_start(monkeypatch):
    """train.main without the training: the cache folder JAX has when each run would start."""
    seen = []

    def start(resolved, out_dir, resume=False, raw_cfg=None):
        seen.append(jax.config.jax_compilation_cache_dir)
        return {"wall_s": 0.0}

    monkeypatch.setattr(train.trainer, "train", start)
    return seen


def test_the_default_is_a_per_user_folder_unless_jax_has_one(suite_cache):
    assert compile_cache.per_user_dir({"XDG_CACHE_HOME": "/x"}) == "/x/catwalk_jax/jax"
    home_cache = os.path.join(os.path.expanduser("~"), ".cache", "catwalk_jax", "jax")
    assert compile_cache.per_user_dir({"XDG_CACHE_HOME": ""}) == home_cache
    assert compile_cache.per_user_dir({}) == home_cache
    assert config_lib.TrainConfig().compile_cache == suite_cache
    help_text = config_lib.help_text()
    assert "  compile_cache  " in help_text and "Here: " in help_text
    assert max(len(line) for line in help_text.splitlines()) <= 100
    code = "from catwalk_jax import compile_cache; print(compile_cache.default_dir())"
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": "/somewhere/of/mine"}
    child = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                           text=True, timeout=120)  # fmt: skip
    assert child.stdout.strip() == "/somewhere/of/mine", child.stderr[-2000:]


def test_apply_switches_the_folder_in_a_process_that_compiled(tmp_path, suite_cache,
                                                              monkeypatch):
    monkeypatch.setattr(compile_cache, "MIN_COMPILE_TIME_S", 0.0)  # tiny programs are written
    monkeypatch.delenv(compile_cache.MIN_COMPILE_TIME_ENV, raising=False)
    folder = tmp_path / "cache"
    compile_cache.apply(str(folder))
    jax.jit(lambda x: x * 2.0 + 1.0)(jnp.ones(3)).block_until_ready()
    written = os.listdir(folder)
    assert any(name.startswith("jit_") for name in written), written
    compile_cache.apply("")
    assert jax.config.jax_compilation_cache_dir is None
    jax.jit(lambda x: x * 3.0 - 1.0)(jnp.ones(3)).block_until_ready()
    assert os.listdir(folder) == written


def test_train_points_jax_at_its_key_before_the_run(tmp_path, suite_cache, cache_at_start):
    folder = str(tmp_path / "cache")
    for i, value in enumerate([None, folder, "", "null"]):
        given = [] if value is None else [f"compile_cache={value}"]
        assert train.main(["experiment=smoke", f"out_dir={tmp_path / str(i)}", *given]) == 0
    assert cache_at_start == [suite_cache, folder, None, None]
    assert jax.config.jax_persistent_cache_min_compile_time_secs == compile_cache.MIN_COMPILE_TIME_S


def test_a_resumed_run_takes_this_machines_folder(tmp_path, suite_cache, cache_at_start,
                                                  monkeypatch):
    run = tmp_path / "run"  # a folder saved on another machine, its cache folder gone
    run.mkdir()
    saved = config_lib.compose(["experiment=smoke", "compile_cache=/nonexistent/cache"])
    (run / "config.yaml").write_text(config_lib.to_yaml(saved))
    monkeypatch.setattr(train.ckpt, "latest_step", lambda directory: 1)
    assert train.main([f"resume={run}", "iterations=2"]) == 0
    assert train.main([f"resume={run}", "iterations=2", "compile_cache="]) == 0
    assert cache_at_start == [suite_cache, None]


def test_a_value_that_cannot_hold_the_cache_is_one_line_exit_2(tmp_path, capsys,
                                                               cache_at_start):
    blocker = tmp_path / "a_file"
    blocker.write_text("keep")
    for bad in (str(blocker), str(blocker / "sub")):
        args = ["experiment=smoke", f"out_dir={tmp_path / 'never'}", f"compile_cache={bad}"]
        assert train.main(args) == train.EXIT_USAGE
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"error: compile_cache={bad!r}: "), err
        assert (f"{str(blocker)!r} is not a folder; allowed: a folder this user can write"
                in err[0])
    assert os.listdir(tmp_path) == ["a_file"] and blocker.read_text() == "keep"
    assert not cache_at_start
