"""Scenarios (see :mod:`onboard.scenario`, where the schema lives so drones share it)."""

from onboard.scenario import (  # noqa: F401
    BOUNDS_CODE,
    BOUNDS_PAPER_TEXT,
    NAMED_BOUNDS,
    PRESET_DIR,
    SCHEMA_VERSION,
    Archive,
    Area,
    Controller,
    Descriptors,
    Evolution,
    Localization,
    Scenario,
    ScenarioError,
    Stall,
    Time,
    Vehicle,
)
