"""jaxplore: learning-based frontier exploration for search-and-rescue robots, in JAX.

The package follows the pipeline (docs/design.md#pipeline); lower modules never import higher ones:
``grid -> worlds -> lidar -> mapping -> frontiers -> planning -> env -> observation -> policy ->
training``, with ``metrics``, ``statistics``, ``baselines`` and ``evaluation`` beside them, and
``bridge`` for a real robot.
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
__version__ = "0.2.0"
