"""The ground-truth world layer: random cluttered worlds, real maps, and the explorable area.

* ``World``: ``occupied: bool[H, W]``, ``start: float32[3]``, ``explorable: bool[H, W]`` (arrays only;
  the resolution is the config's, or the ``target_resolution_m`` a map was loaded at).
* ``generate(key, cfg)`` / ``generate_batch(keys, cfg)``: random USAR-like worlds (``generator``).
* ``load_map(path, ...)``: PNG / PGM / ``map_server`` YAML maps, resampled (``maps``);
  ``find_maps`` and ``load_map_for`` (a map in a world of a config's exact shape) for studies.
* ``explorable_mask`` and ``coverage``: the area that coverage is measured against (``explorable``).
"""

from jaxplore.sim.worlds.explorable import coverage, explorable_mask, sample_start
from jaxplore.sim.worlds.generator import generate, generate_batch
from jaxplore.sim.worlds.maps import (
    DUNGEON,
    ENCODINGS,
    IPA,
    MapData,
    MapEncoding,
    find_maps,
    load_map,
    load_map_for,
    read_map,
    resample,
)
from jaxplore.sim.worlds.world import World

__all__ = [
    "DUNGEON",
    "ENCODINGS",
    "IPA",
    "MapData",
    "MapEncoding",
    "World",
    "coverage",
    "explorable_mask",
    "find_maps",
    "generate",
    "generate_batch",
    "load_map",
    "load_map_for",
    "read_map",
    "resample",
    "sample_start",
]
