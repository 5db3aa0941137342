"""The simulator's scenarios by name (a light module: the command line lists them as choices)."""

from __future__ import annotations

from enum import Enum


class Scenario(str, Enum):
    """What the simulated sensor does (imucal.sim.simulator documents each)."""

    STATIC = "static"
    SIX_POSITION = "six-position"
    MULTI_POSITION = "multi-position"
    FLIGHT = "flight"
    DRONE = "drone"
    PREFLIGHT = "preflight"
    WARM_UP = "warm-up"
    HAND_HELD = "hand-held"


SCENARIOS = tuple(s.value for s in Scenario)
