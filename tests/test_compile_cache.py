"""The command line's persistent compilation cache: where it goes, a user's own setting kept,
and a run of the console script filling it."""

import os
import subprocess
import sys

import jax
import pytest

from bearing_jax.compile_cache import (
    CACHE_DIR_VARIABLE,
    default_cache_dir,
    use_compilation_cache,
)

SETTINGS = (
    "jax_compilation_cache_dir",
    "jax_persistent_cache_min_compile_time_secs",
)


@pytest.fixture
def restored_settings():
    before = {name: jax.config.values[name] for name in SETTINGS}
    yield before
    for name, value in before.items():
        jax.config.update(name, value)


def test_default_directory_follows_xdg_cache_home(tmp_path):
    assert default_cache_dir({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "bearing-jax" / "xla"
    assert default_cache_dir({}).parts[-3:] == (".cache", "bearing-jax", "xla")


def test_a_users_cache_variable_is_left_alone(tmp_path, restored_settings):
    for value in (str(tmp_path / "mine"), ""):  # a directory of their own, or off
        environ = {CACHE_DIR_VARIABLE: value, "XDG_CACHE_HOME": str(tmp_path)}
        assert use_compilation_cache(environ) is None
        assert {n: jax.config.values[n] for n in SETTINGS} == restored_settings
    assert not (tmp_path / "bearing-jax").exists()


def test_the_cache_is_created_and_configured(tmp_path, restored_settings):
    directory = use_compilation_cache({"XDG_CACHE_HOME": str(tmp_path / "cache")})
    assert directory == tmp_path / "cache" / "bearing-jax" / "xla" and directory.is_dir()
    assert jax.config.values["jax_compilation_cache_dir"] == str(directory)
    assert jax.config.values["jax_persistent_cache_min_compile_time_secs"] == 0.0


def test_an_uncreatable_directory_leaves_the_cache_off(tmp_path, restored_settings):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert use_compilation_cache({"XDG_CACHE_HOME": str(blocker)}) is None
    assert {n: jax.config.values[n] for n in SETTINGS} == restored_settings


def test_the_command_stores_its_compiled_programs(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != CACHE_DIR_VARIABLE}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    command = [sys.executable, "-m", "bearing_jax.cli", "simulate", "--fault", "outer"]
    command += ["--rpm", "1750", "--duration", "0.02", "--out", str(tmp_path / "run.npz"), "-q"]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    stored = list((tmp_path / "bearing-jax" / "xla").iterdir())
    assert stored, "no compiled program was stored"
