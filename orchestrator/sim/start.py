"""``[plant] start = "read"``: x(0)'s mean taken from the FMU itself (issue 18).

Some FMUs start where their physics puts them (a chassis settled under gravity, a sensor
block with its bias) and take no initial state from outside. With ``start = "read"`` the
plant is initialised once with its parameters and held inputs, its mapped state is read,
and that state becomes the design model's x0: the plan, the Kalman filter's prior mean and
every run start from it. The x(0) draws do not reach such a plant (said once).
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np

from ..config.scenario import Scenario
from ..notes import note
from .fmuplant import map_fmu
from .isolation import IsolatedPlant

__all__ = ["read_start"]

_READ: dict[str, np.ndarray] = {}  # what this process read, by FMU and what was written to it


def read_start(scenario: Scenario, *, say: bool = True) -> Scenario:
    """The scenario with ``[model]``'s x0 replaced by the state its FMU reads after
    initialisation, where ``[plant] start = "read"``; the scenario itself otherwise."""
    spec = scenario.plant
    if spec.start != "read":
        return scenario
    mapped = map_fmu(spec, scenario.model, C_act=scenario.planning.C_act, notes=False)
    key = json.dumps([mapped.identity["sha256"], mapped.parameters, mapped.inputs, mapped.h], sort_keys=True)
    if key not in _READ:
        plant = IsolatedPlant(mapped)
        try:
            plant.start(scenario.model.x0)  # no initial_state is mapped: nothing of x0 is written
            _READ[key] = np.asarray(plant.state(), dtype=float)
        finally:
            plant.close()
        if say:
            read = ", ".join(f"{n} = {v:.6g}" for n, v in zip(spec.map.state, _READ[key], strict=True))
            note(f'[plant] start = "read": x(0) is {read}, as {mapped.name} starts (not [noise] x0)')
    return replace(scenario, model=scenario.model.with_(x0=_READ[key]))
