"""Fault campaigns: episodes drawn from a scenario distribution, run in parallel, summarised.

* :mod:`.distribution`: the scenario record (:class:`Scenario`), the distribution it is drawn
  from (:class:`ScenarioDistribution`), presets and TOML files.
* :mod:`.plant`: the plant the simulator runs (perturbed inertias, friction) and the sensor.
* :mod:`.episode`: one (scenario, method) episode, never raising, as a JSON-ready record.
* :mod:`.engine`: serial and Ray execution, one atomically written file per episode, resume.
* :mod:`.summary`: survival statistics, tables and figures of a finished campaign.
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
    sample_scenarios,
)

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
