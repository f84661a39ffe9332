"""Where the ``hissd`` command keeps compiled programs (JAX's persistent cache)."""

import subprocess
import sys

from hissd.compilation import compilation_cache_dir, use_persistent_cache


def test_the_cache_is_under_the_user_cache_home_unless_a_variable_says_otherwise(tmp_path):
    home = {"XDG_CACHE_HOME": str(tmp_path)}
    assert compilation_cache_dir(home) == tmp_path / "hissd" / "jax"
    assert compilation_cache_dir({**home, "HISSD_COMPILATION_CACHE": "/x"}).as_posix() == "/x"
    # JAX's own variable wins: the test suite and the scripts set it
    jax_dir = {**home, "HISSD_COMPILATION_CACHE": "/x", "JAX_COMPILATION_CACHE_DIR": "/y"}
    assert compilation_cache_dir(jax_dir).as_posix() == "/y"
    assert compilation_cache_dir({**jax_dir, "HISSD_COMPILATION_CACHE": "OFF"}) is None


def test_use_persistent_cache_sets_jax_variable_and_is_off_when_asked(tmp_path):
    environ = {"XDG_CACHE_HOME": str(tmp_path)}
    assert use_persistent_cache(environ) == tmp_path / "hissd" / "jax"
    assert (tmp_path / "hissd" / "jax").is_dir()
    assert environ["JAX_COMPILATION_CACHE_DIR"] == str(tmp_path / "hissd" / "jax")
    off = {"XDG_CACHE_HOME": str(tmp_path / "other"), "HISSD_COMPILATION_CACHE": "off"}
    assert use_persistent_cache(off) is None and "JAX_COMPILATION_CACHE_DIR" not in off
    # a directory that cannot be made leaves compiling as it was
    blocked = tmp_path / "file"
    blocked.write_text("")
    unusable = {"HISSD_COMPILATION_CACHE": str(blocked / "jax")}
    assert use_persistent_cache(unusable) is None and "JAX_COMPILATION_CACHE_DIR" not in unusable


def test_the_command_stores_compiled_programs_in_the_cache(tmp_path):
    """A process that starts JAX after use_persistent_cache writes its compiled programs
    there (what every ``hissd`` command does before it compiles)."""
    code = (
        "from hissd.compilation import use_persistent_cache, jit\n"
        "use_persistent_cache()\n"
        "import jax, jax.numpy as jnp\n"
        "jax.config.update('jax_persistent_cache_min_compile_time_secs', 0.0)\n"
        "print(jit(lambda x: jnp.sin(x) * 2)(jnp.ones(3)).sum())\n"
    )
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "XDG_CACHE_HOME": str(tmp_path),
           "JAX_PLATFORMS": "cpu"}  # fmt: skip
    subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True)
    assert any((tmp_path / "hissd" / "jax").iterdir())
