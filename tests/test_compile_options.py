"""``JAXPLORE_TRAINING_OPT_LEVEL``: read strictly, passed to XLA, part of the compiled-program cache."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplore.training import compiled
from jaxplore.training.compile_options import OPT_LEVEL_VARIABLE, training_jit, training_opt_level
from jaxplore.training.config import TrainConfig
from toy_env import ToyConfig, ToyEnv


def _program(x):
    # Enough fused elementwise work and a reduction for LLVM's level to matter to the code it emits.
    return jnp.sum(jnp.tanh(x * 1.7 + 0.3) * jnp.exp(-x * x), axis=-1)


@pytest.mark.parametrize("raw, level", [("", None), (" 2 ", 2), ("0", 0), ("3", 3)])
def test_the_variable_is_read_as_a_level(monkeypatch, raw, level):
    monkeypatch.setenv(OPT_LEVEL_VARIABLE, raw)
    assert training_opt_level() == level


@pytest.mark.parametrize("raw", ["4", "-1", "fast", "2.0"])
def test_a_bad_level_is_refused_naming_the_variable(monkeypatch, raw):
    monkeypatch.setenv(OPT_LEVEL_VARIABLE, raw)
    with pytest.raises(ValueError, match=OPT_LEVEL_VARIABLE):
        training_jit(_program)


def test_each_level_compiles_and_agrees_with_plain_jit_to_rounding(monkeypatch):
    x = jax.random.normal(jax.random.PRNGKey(0), (64, 33))
    want = np.asarray(jax.jit(_program)(x))
    for raw in ("0", "1", "2", "3"):
        monkeypatch.setenv(OPT_LEVEL_VARIABLE, raw)
        got = np.asarray(training_jit(_program)(x))
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_the_level_reaches_xla_as_a_compile_option(monkeypatch):
    # XLA reads jit's compiler_options (an option it does not know fails the compile) ...
    with pytest.raises(Exception, match="no_such_option"):
        jax.jit(_program, compiler_options={"xla_no_such_option": 1})(jnp.ones((2, 3)))
    # ... and training_jit hands it the level, and nothing when the variable is unset.
    seen = []
    real_jit = jax.jit
    monkeypatch.setattr(jax, "jit", lambda fn, **kw: seen.append(kw) or real_jit(fn, **kw))
    monkeypatch.setenv(OPT_LEVEL_VARIABLE, "2")
    training_jit(_program, donate_argnums=())(jnp.ones((2, 3)))
    monkeypatch.delenv(OPT_LEVEL_VARIABLE)
    training_jit(_program)(jnp.ones((2, 3)))
    assert seen == [
        {"donate_argnums": (), "compiler_options": {"xla_backend_optimization_level": 2}},
        {},
    ]


def test_the_program_cache_keeps_levels_apart(monkeypatch):
    env, cfg = ToyEnv(ToyConfig()), TrainConfig(n_envs=2)
    monkeypatch.delenv(OPT_LEVEL_VARIABLE, raising=False)
    plain = compiled.update(env, cfg)
    assert compiled.update(env, cfg) is plain
    monkeypatch.setenv(OPT_LEVEL_VARIABLE, "2")
    at_two = compiled.update(env, cfg)
    assert at_two is not plain and compiled.update(env, cfg) is at_two
    monkeypatch.delenv(OPT_LEVEL_VARIABLE)
    assert compiled.update(env, cfg) is plain
