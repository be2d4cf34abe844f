"""Fault campaigns, the library's part: what a campaign draws and the plant it runs on.

* :mod:`.distribution`: the scenario record (:class:`Scenario`), the distribution it is drawn
  from (:class:`ScenarioDistribution`), presets and TOML files.
* :mod:`.sampling`: drawing scenarios from it, reproducibly (:func:`sample_scenarios`).
* :mod:`.plant`: the plant the simulator runs (perturbed inertias, friction) and the sensor.

Running the episodes (serially or on Ray) and summarising them is the application's
(:mod:`ftc_opt.app.campaign`).
"""

from .distribution import (
    PRESETS,
    FailureSpec,
    MotionSpec,
    PlantSpec,
    Scenario,
    ScenarioDistribution,
    SensorSpec,
    load_distribution,
)
from .sampling import sample_scenarios

__all__ = [
    "PRESETS",
    "FailureSpec",
    "MotionSpec",
    "PlantSpec",
    "Scenario",
    "ScenarioDistribution",
    "SensorSpec",
    "load_distribution",
    "sample_scenarios",
]
