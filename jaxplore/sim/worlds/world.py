"""The ground-truth world: a typed pytree of arrays only.

A ``World`` holds no resolution: the grid's cell size is the simulator's ``EnvConfig.resolution_m``
for generated worlds, and the ``target_resolution_m`` a map was loaded at for real maps (``load_map``
resamples to it). Keeping floats out of the pytree keeps every field an array, so worlds batch,
``vmap`` and pass through ``jit`` without static metadata.
"""

from __future__ import annotations

import jax
from flax import struct


@struct.dataclass
class World:
    """A ground-truth environment (batched worlds carry leading batch axes on every field).

    Poses are in the grid's map frame: metres from the corner of cell ``(0, 0)``, ``x`` along
    columns, ``y`` along rows, yaw counter-clockwise from ``+x`` (docs/design.md#conventions).
    """

    occupied: jax.Array  # bool[H, W]: ground truth, True = occupied
    start: jax.Array  # float32[3]: start pose (x m, y m, yaw rad), free with clearance
    explorable: (
        jax.Array
    )  # bool[H, W]: free cells the robot disc can sweep from the start + bounding occupied cells

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the grid (the last two axes)."""
        return tuple(self.occupied.shape[-2:])
