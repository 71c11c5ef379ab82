"""Input checks shared by the whole package: one way to refuse bad input, one way to skip traced values.

The lowest layer of ``jaxplore``: it imports only jax and numpy, so every module may use it.

- ``require(ok, message)``: raise ``ValueError(message)`` unless ``ok``. Config ``__post_init__``
  methods and input checks state each rule as one call, with a message that names the field, the
  rule and the value given (``"SensorConfig.n_beams must be >= 2, got 1"``).
- ``require_fields(config, names, rule, ok)``: the same rule for several fields of a config,
  each refused as ``"<Class>.<field> must be <rule>, got <value>"``.
- ``is_finite_real(value)``: a real number (Python or numpy, not a bool) that is finite; what a
  length, a threshold or a count in a config must be before it is compared.
- ``is_traced(*values)``: whether any value is a jax tracer (inside ``jit``, ``vmap``, ``grad``...).
  Checks that need concrete numbers (a finite pose, probabilities in [0, 1]) skip traced values: the
  same function then runs unchecked inside the caller's own transformation, and is checked at the
  edge, where the values are concrete.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable

import jax

# ``jax.core.Tracer`` is the one public name of the tracer class (jax 0.4 to 0.10; the other
# ``jax.core`` names moved to ``jax.extend.core`` or were removed, this one stays). Since jax 0.8.2
# a tracer is no longer a subclass of ``jax.Array`` at runtime (``isinstance(x, jax.Array)`` is true
# for concrete and traced arrays alike), so the tracer class is the test; it is named here only.
_TRACER = jax.core.Tracer


def is_traced(*values) -> bool:
    """True if any of ``values`` is a jax tracer (an abstract value inside a transformation).

    Concrete values (Python numbers, numpy arrays, ``jax.Array`` on a device, ``None``) are not
    traced. Only the values themselves are looked at, not the leaves of containers.
    """
    return any(isinstance(value, _TRACER) for value in values)


def require(ok: bool, message: str) -> None:
    """Raise ``ValueError(message)`` unless ``ok``.

    ``message`` names what is wrong and the value given, e.g. ``f"EnvConfig.i_max must be >= 1,
    got {i_max}"``, so the error alone says which input to fix. An f-string message is formatted
    whether or not it is raised (a few microseconds): for checks that run once (configs, the edge
    of a public function), not per message of a stream (``bridge.LaserScan.validate`` runs for
    every scan and keeps ``if ...: raise``).
    """
    if not ok:
        raise ValueError(message)


def require_fields(config, names, rule: str, ok: Callable[[object], bool]) -> None:
    """``require`` one rule of each field ``names`` of ``config``, in order.

    The first field whose value fails ``ok(value)`` raises ``ValueError("<Class>.<name> must be
    <rule>, got <value>")``, e.g. ``require_fields(self, ("k_max", "kmeans_iters"), ">= 1",
    lambda v: v >= 1)`` in a ``__post_init__``.
    """
    owner = type(config).__name__
    for name in names:
        value = getattr(config, name)
        require(ok(value), f"{owner}.{name} must be {rule}, got {value}")


def is_finite_real(value) -> bool:
    """True if ``value`` is a finite real number: an ``int``, ``float`` or numpy scalar, not a bool.

    ``bool`` is excluded although it is an ``int`` in Python: ``True`` as a length or a threshold
    is a mistake in a config file, not 1.
    """
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
