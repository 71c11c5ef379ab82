"""jaxplore: learning-based frontier exploration for search-and-rescue robots, in JAX.

The folders follow the pipeline (docs/design.md#layering), lowest first, and no module imports from a
higher one: ``config``, ``sim`` (worlds, lidar, mapping, frontiers, planning, observation, env,
metrics), the networks ``policy`` and ``scorer``, ``training``, ``study`` (baselines, episodes,
evaluation, statistics, report), ``bridge`` for a real robot, ``soft`` (the differentiable simulator),
and the front doors ``cli`` and ``gym``.
"""

from jaxplore.config import (
    EnvConfig,
    FrontierConfig,
    ObservationConfig,
    PlanningConfig,
    SensorConfig,
    WorldConfig,
)

__all__ = [
    "EnvConfig",
    "FrontierConfig",
    "ObservationConfig",
    "PlanningConfig",
    "SensorConfig",
    "WorldConfig",
]
__version__ = "0.4.0"
