"""The scenario file's key reference (``docs/scenario.md``), generated from the loader's own
definitions: the tables it accepts (:data:`.scenario.TABLES`), each table's keys, types and
defaults (the dataclasses :func:`.tables.read_table` reads), and a meaning for each key held
here beside them. A test holds the three together and the file equal to :func:`markdown`, so
the reference cannot drift from what the loader does. Regenerate it with::

    python -m onoff_cosim.orchestrator.config.reference > docs/scenario.md
"""

from __future__ import annotations

import dataclasses
import types
import typing

from onoff_cosim.controller.planning import PlanningSettings, Sensing

from .limits import MAX_EXTENDS_DEPTH, MAX_SCENARIO_BYTES, MAX_STEPS_PER_PERIOD, format_bytes
from .scenario import _MODEL_KEYS, _OPTIONAL, TABLES, Disturbance, PlantMap, PlantSpec
from .tables import table_keys

__all__ = ["MEANING", "accepted_keys", "markdown"]

#: What each key of each table means; the table ``plant.parameters`` and ``plant.inputs``
#: take any FMU variable name.
MEANING: dict[str, dict[str, str]] = {
    "scenario": {
        "description": "one line saying what the scenario is (shown by `run` and in recordings)",
        "extends": "a built-in scenario name or a path (relative to this file) whose tables this file overrides, "
        "key by key",
    },
    "model": {
        "A": "state matrix of the discrete design model x(k+1) = A x(k) + B u(k) + d + Bw w(k), eq. (1) (n x n)",
        "B": "input matrix per volt of the command (n x 1)",
        "Bw": "disturbance input matrix (n x m); default: B (the disturbance is a voltage on the drive)",
        "C": "output matrix of the measurement y(k) = C x(k) + v(k), eq. (2) (p x n)",
        "Ts": "sample time of the control period [s]",
        "offset": "the constant d of a plant linearised about an operating point (n entries); default: zero",
        "output_offset": "the constant d_y of the measured output, y(k) = C x(k) + d_y + v(k) (a sensor's bias, "
        "an ADC's offset; p entries, one per row of C); default: zero",
    },
    "input": {
        "levels": "the OFF and ON values of the binary input (the command's two levels, in its unit: V, W, ...)",
        "unit": "the command's unit, for recordings (default: the FMU command input's declared unit)",
    },
    "noise": {
        "Q": "covariance of the per-period disturbance w(k) (a number, or m x m)",
        "R": "covariance of the measurement noise v(k) (p x p)",
        "P0": "covariance of the initial state x(0) (n x n)",
        "x0": 'mean of the initial state (n entries); default: zero (the FMU\'s start with [plant] start = "read")',
    },
    "task": {
        "N": "horizon: the number of control periods; only the state at N matters",
        "xd": "target final state x_d (n entries)",
        "W": "positive definite weight of the final error: the cost is (x(N) - xd)' W (x(N) - xd) (n x n)",
    },
    "sensing": {
        "measurements": "number of sensor samples over the horizon (a)",
        "times": "fixed measurement steps instead of searching for them (a list of a steps in 0..N-1)",
        "update_policy": 'when the input is re-optimised: "single" (once, after the last measurement), '
        '"all" (after every measurement) or "auto" (the paper\'s algorithm for multiple updates)',
        "delay": "computation delay Td in control periods between a measurement and its update",
        "energy_per_sample": "energy of one sensor sample [J], for the energy study and the recordings",
        "gate": "the online check of a measurement: one whose innovation y - C xhat exceeds this many standard "
        "deviations of its predicted spread sqrt(C P(k/k-1) C' + R), or is not finite, is rejected and "
        "treated as missed (the Python controller, the exported C and its FMU alike); inf: only the "
        "finite check",
    },
    "disturbance": {
        "ripple_amplitude": "amplitude of the supply ripple added at the fine step (in the command's unit)",
        "ripple_frequency": "frequency of the ripple [Hz]; 0: no ripple",
        "ripple_phase": "phase of the ripple at t = 0 [rad]",
    },
    "planning": {
        "objective": 'what Step 2 minimises: "closed-loop" (the predicted cost with updates) or "paper" '
        "(the paper's reduced objective: the trace of the final covariance)",
        "samples": "Monte Carlo samples of Step 3's check of the update times (and of the closed-loop search)",
        "rel_tol": "relative tolerance of Step 3: update times whose cost is within it count as equal",
        "energy_weight": "weight of the switching energy in eq. (23) [cost per J]; 0: the paper's objective",
        "C_act": "the actuator's capacitance for the switching energy 1/2 C V^2 per switch [F]",
        "open_loop_gap": "absolute optimality gap of the open-loop search; default: 1e-9 x trace(W P_N)",
        "time_limit": "seconds each planning search may take before it stops with its best so far",
        "actuation": 'how the actuator\'s energy is counted: "capacitive" (1/2 C_act V^2 per switch-on, the '
        'paper\'s piezo) or "power" (actuator_power while ON: a motor, a heater); [plant.map] energy, '
        "an FMU's own counter, overrides it in runs",
        "actuator_power": 'the actuator\'s power while ON [W], with actuation = "power"',
        "interim": "a closed-loop plan with two measurements may choose the inputs between them from the "
        "first measurement (a table over its innovation) where that lowers the predicted cost; false: never",
        "hedge": "a closed-loop plan of the auto policy may update at each measurement, the tails before the "
        "last aimed at shifted targets chosen for the closed-loop cost, where that beats the single update; "
        "false: never",
    },
    "plant": {
        "fmu": "the plant: a .fmu file, a model source folder, or builtin:NAME (paths relative to this file)",
        "step": "communication step of the co-simulation [s]; must divide Ts, at most "
        f"{MAX_STEPS_PER_PERIOD} steps a period; default: Ts / 10",
        "parameters": "a table of FMU parameters set before every run (NAME = number)",
        "inputs": "a table of FMU inputs held at a value for the whole run (NAME = number or true/false)",
        "fmi_version": "FMI version a model folder or built-in model is built for (1, 2 or 3); a .fmu says its own",
        "step_timeout": "seconds of wall time one communication step may take before the plant counts as hung",
        "validation": 'FMPy\'s validation problems: "error" refuses the FMU, "warn" says them and runs it',
        "model_tolerance": "largest model error of [model] against the plant over a probe period (README: model error)",
        "instances": '"reset" reuses one instance (FMI reset), "fresh" instantiates for each run, '
        '"auto" checks the reset first',
        "interface": '"co-simulation", "model-exchange" (stepped with CVode) or "auto" '
        "(co-simulation where the FMU has it)",
        "tolerance": "CVode's relative tolerance for model exchange (1e-14 to 1); default: the FMU's, else 1e-8",
        "disturbance": '"none": the plant takes no disturbance input, so [noise] Q never reaches it (said)',
        "initial_state": '"fixed": the plant starts where its FMU starts, not at the drawn x(0) (said)',
        "start": '"read": the mean of x(0) is the state the FMU reads after initialisation',
        "output_limit": "a state or measured output larger in magnitude is a plant failure",
        "memory_limit": 'memory the plant\'s process may map beyond its start: bytes, "2 GiB" or a share '
        '"50%" of the machine',
        "max_unpacked": 'largest size the FMU archive may unpack to (bytes or "1 GiB")',
    },
    "plant.map": {
        "command": "the FMU input that takes the binary command (Boolean, or a number with command_levels)",
        "command_levels": "the values written to a non-Boolean command for OFF and ON (two numbers or Booleans)",
        "disturbance": 'the FMU input that takes the disturbance w (in the command\'s unit); "command": w rides '
        "on the command (the command input is written level + w)",
        "measured": "the FMU outputs measured by the sensor (C x), in the order of C's rows",
        "state": "the FMU outputs or locals that are the state x, in the order of A",
        "initial_state": "the FMU parameters that set the initial state x(0), in the order of A",
        "switches": "an FMU output counting switch-ons (the recording's count, instead of the controller's)",
        "energy": "an FMU output of the actuator energy spent [J]",
        "voltage": "an FMU output of the applied input level (a voltage, a power), recorded at the fine step",
    },
}

_DESIGN_TYPES = {"N": "integer", "Ts": "number", "levels": "two numbers", "unit": "string"}
_DESIGN_TYPES.update(dict.fromkeys(("xd", "x0", "offset"), "list of n numbers"))
_DESIGN_TYPES["output_offset"] = "list of p numbers"
_CLASSES = {"sensing": Sensing, "disturbance": Disturbance, "planning": PlanningSettings, "plant": PlantSpec}
_CLASSES["plant.map"] = PlantMap
_FREE_TABLES = {"plant.parameters", "plant.inputs"}


_INTRO = {
    "model": "The design model the controller plans with, eqs. (1)-(2); `onoff-cosim identify` writes one.",
    "plant.map": "Which FMU variables serve the controller. Unset entries come from the model folder's "
    "`plant.toml`; a bare .fmu is mapped in full here.",
}


def accepted_keys() -> dict[str, tuple[str, ...]]:
    """Every table the loader reads and its keys, from the loader's own definitions."""
    keys = {"scenario": ("description", "extends")}
    keys.update(_MODEL_KEYS)
    keys["input"] = (*_MODEL_KEYS["input"], "unit")  # the recordings' unit, not the design model's
    for table, cls in _CLASSES.items():
        keys[table] = tuple(k for k in table_keys(cls) if not (table == "plant" and k == "map"))
    order = [*TABLES, "plant.map"]
    return {t: keys[t] for t in order}


def _type(cls, key: str) -> str:
    hint = typing.get_type_hints(cls)[key]
    union = isinstance(hint, types.UnionType)
    options = [a for a in typing.get_args(hint) if a is not type(None)] if union else [hint]
    names = []
    for option in options:
        if typing.get_origin(option) is tuple:
            names.append("name or list of names" if typing.get_args(option)[:1] == (str,) else "list")
        elif option is tuple:
            names.append("list")
        else:
            kinds = {float: "number", int: "integer", str: "string", dict: "table", bool: "true or false"}
            names.append(kinds.get(option, "size"))
    return " or ".join(dict.fromkeys(names))


def _default(cls, key: str) -> str:
    f = next(f for f in dataclasses.fields(cls) if f.name == key)
    value = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
    if value is None or value == () or value == {}:
        return "(unset)"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple):
        return "[" + ", ".join(f'"{v}"' if isinstance(v, str) else str(v) for v in value) + "]"
    return repr(value)


def _row(table: str, key: str) -> str:
    if table in _CLASSES:
        kind, default = _type(_CLASSES[table], key), _default(_CLASSES[table], key)
    elif table == "scenario":
        kind, default = "string", "(unset)"
    else:
        kind = _DESIGN_TYPES.get(key, "matrix (a number for 1 x 1)")
        default = "required" if key not in _OPTIONAL else str(_OPTIONAL[key]).replace("None", "(unset)")
        default = "(unset)" if (table, key) == ("input", "unit") else default
    return f"| `{key}` | {kind} | {default} | {MEANING[table][key]} |"


def markdown() -> str:
    """The text of ``docs/scenario.md``."""
    lines = [
        "# Scenario files: every key",
        "",
        "<!-- Generated by `python -m onoff_cosim.orchestrator.config.reference > docs/scenario.md`",
        "     from the loader's own definitions; a test holds this file equal to it. -->",
        "",
        "A scenario is a TOML file of the tables below; `extends` takes another scenario's tables and",
        "overrides them key by key. Paths in a scenario are relative to the scenario file. Matrices are",
        "nested lists (`[[1.0, 0.0], [0.0, 1.0]]`); a number stands for a 1 x 1 matrix. Any other key or",
        "table is refused, naming the file, the table and the key.",
        "",
        f"A scenario file, together with the files it extends, holds at most {format_bytes(MAX_SCENARIO_BYTES)}"
        " (TOML's",
        f"reader takes a second or two for that much), and a chain of `extends` at most {MAX_EXTENDS_DEPTH} files.",
    ]
    for table, keys in accepted_keys().items():
        lines += ["", f"## [{table}]", ""] + ([_INTRO[table], ""] if table in _INTRO else [])
        lines += ["| key | type | default | meaning |", "| --- | --- | --- | --- |"]
        lines += [_row(table, key) for key in keys]
    lines += [
        "",
        "## [plant.parameters] and [plant.inputs]",
        "",
        "Any of the FMU's parameters (`[plant.parameters]`, numbers) or inputs (`[plant.inputs]`, numbers or",
        "true/false), by their FMU names: set before every run, inputs held for the whole run.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover - the regeneration command in the docstring
    print(markdown(), end="")
