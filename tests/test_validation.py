"""``jaxplore.validation``: tracer detection under every transformation, ``require``, ``is_finite_real``."""

from __future__ import annotations

import ast
import dataclasses
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplore import validation
from jaxplore.validation import is_finite_real, is_traced, require, require_fields

CONCRETE = [0, 1.5, True, None, "text", np.float32(2.0), np.zeros(3), jnp.zeros(3), jnp.float32(1.0)]


@pytest.mark.parametrize("value", CONCRETE, ids=lambda v: type(v).__name__)
def test_concrete_values_are_not_traced(value):
    assert not is_traced(value)


def test_no_values_are_not_traced():
    assert not is_traced()


def test_traced_under_jit_vmap_grad_and_eval_shape():
    seen = {}

    def probe(name):
        def fn(x):
            seen[name] = is_traced(x)
            return jnp.sum(x * 1.0)

        return fn

    x = jnp.arange(3.0)
    jax.jit(probe("jit"))(x)
    jax.vmap(probe("vmap"))(x)
    jax.grad(probe("grad"))(x)
    jax.eval_shape(probe("eval_shape"), x)
    assert seen == {"jit": True, "vmap": True, "grad": True, "eval_shape": True}


def test_any_traced_value_counts_and_static_ones_do_not():
    seen = []

    def fn(x, n):
        seen.append((is_traced(n), is_traced(x, n), is_traced(n, x), is_traced(np.ones(2), n)))
        return x

    jax.jit(fn, static_argnums=1)(jnp.ones(2), 3)
    assert seen == [(False, True, True, False)]


def test_containers_are_not_searched():
    seen = []
    jax.jit(lambda x: seen.append((is_traced((x,)), is_traced(*(x,)))) or x)(jnp.ones(2))
    assert seen == [(False, True)]


def test_require_raises_the_message_unchanged():
    require(True, "never raised")
    with pytest.raises(ValueError, match=r"^X\.n must be >= 1, got 0$"):
        require(False, "X.n must be >= 1, got 0")
    # numpy booleans are accepted as the condition.
    require(np.bool_(True), "never raised")
    with pytest.raises(ValueError, match="numpy"):
        require(np.float32(2.0) < 1, "numpy")


@dataclasses.dataclass(frozen=True)
class _Sizes:
    a: int = 1
    b: int = 2
    c: int = 3


def test_require_fields_names_the_first_field_that_fails():
    require_fields(_Sizes(), ("a", "b", "c"), ">= 1", lambda v: v >= 1)
    with pytest.raises(ValueError, match=r"^_Sizes\.b must be >= 1, got 0$"):
        require_fields(_Sizes(b=0, c=-1), ("a", "b", "c"), ">= 1", lambda v: v >= 1)
    with pytest.raises(ValueError, match=r"^_Sizes\.c must be in \[0, 2\], got 3$"):
        require_fields(_Sizes(), ("c", "a"), "in [0, 2]", lambda v: 0 <= v <= 2)
    require_fields(_Sizes(a=-5), (), "> 0", lambda v: v > 0)  # no fields, nothing checked


@pytest.mark.parametrize(
    "value, ok",
    [
        (0, True),
        (-3, True),
        (0.25, True),
        (np.float32(1.5), True),
        (np.int64(7), True),
        (float("inf"), False),
        (float("-inf"), False),
        (float("nan"), False),
        (np.float64("nan"), False),
        (True, False),
        (np.bool_(True), False),
        ("1.0", False),
        (None, False),
        (1 + 0j, False),
        (np.ones(1), False),
    ],
)
def test_is_finite_real(value, ok):
    assert is_finite_real(value) is ok


def test_validation_is_the_lowest_layer():
    """It may import only the standard library, jax and numpy (so every module can use it)."""
    tree = ast.parse(Path(validation.__file__).read_text())
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module != "__future__":
            roots.add(node.module.split(".")[0])
    third_party = roots - set(sys.stdlib_module_names)
    assert third_party <= {"jax", "numpy"}, third_party
