"""`enable_compilation_cache`: the folder and threshold it sets, "off", and a bad threshold;
`hoist_large_constants`: a closed-over table reaches the program as an argument."""

import jax
import jax.numpy as jnp
import pytest

from neonav_jax.train.cache import enable_compilation_cache, hoist_large_constants


@pytest.fixture
def restore_jax_cache():
    keys = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs")
    old = {k: getattr(jax.config, k) for k in keys}
    yield
    for k, v in old.items():
        jax.config.update(k, v)


def test_folder_threshold_off_and_a_bad_threshold(tmp_path, monkeypatch, restore_jax_cache):
    monkeypatch.setenv("NEONAV_JAX_CACHE_MIN_S", "2.5")
    assert enable_compilation_cache(tmp_path / "xla") == tmp_path / "xla"
    assert (tmp_path / "xla").is_dir()
    assert jax.config.jax_compilation_cache_dir == str(tmp_path / "xla")
    assert jax.config.jax_persistent_cache_min_compile_time_secs == 2.5
    monkeypatch.setenv("NEONAV_JAX_CACHE", "off")
    assert enable_compilation_cache() is None
    monkeypatch.setenv("NEONAV_JAX_CACHE_MIN_S", "one second")
    with pytest.raises(ValueError, match="NEONAV_JAX_CACHE_MIN_S='one second'"):
        enable_compilation_cache(tmp_path / "xla")


def test_a_closed_over_table_is_an_argument_not_a_constant():
    table = jnp.arange(50_000, dtype=jnp.float32)  # 200 kB, printed as ~0.6 MB of HLO text
    key = "jax_use_simplified_jaxpr_constants"
    old = getattr(jax.config, key)
    try:
        jax.config.update(key, False)
        embedded = jax.jit(lambda i: table[i]).lower(3).as_text()
        assert hoist_large_constants()
        hoisted = jax.jit(lambda i: table[i]).lower(3).as_text()
        assert float(jax.jit(lambda i: table[i])(3)) == 3.0
    finally:
        jax.config.update(key, old)
    assert len(embedded) > 200_000 and len(hoisted) < 20_000, (len(embedded), len(hoisted))
