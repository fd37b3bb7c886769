"""Configuration: scenario files (one frozen dataclass per TOML table), plans and lookup-table files."""

from .scenario import BUILTIN_SCENARIOS, PlantMap, PlantSpec, Scenario, ScenarioError, load_scenario

__all__ = ["BUILTIN_SCENARIOS", "PlantMap", "PlantSpec", "Scenario", "ScenarioError", "load_scenario"]
