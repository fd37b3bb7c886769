"""Identify the discrete design model (A, B, offset) at Ts from an FMU's own responses."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from onoff_cosim.controller.model import DEFAULT_LEVELS, model_error
from onoff_cosim.plant_fmu import PlantData, is_fmu_source_dir

from ..config.limits import MAX_STEPS_PER_PERIOD
from ..config.scenario import PlantMap, PlantSpec
from ..config.tables import FieldError, message_of
from ..errors import UserError
from ..notes import warn
from .fmuplant import FMUPlant, map_fmu
from .isolation import IsolatedPlant
from .plant import PlantError

__all__ = ["Identification", "bare_fmu_plant", "identify"]


@dataclass(frozen=True)
class Identification:
    r"""Least-squares fit of the affine :math:`x(k+1) = A x(k) + B u(k) + d` to sampled FMU
    responses around the operating point ``around``.

    ``fit_error`` is the root mean square over all samples of the one-period residual's
    :func:`~onoff_cosim.controller.model.model_error` (its W-norm relative to the model's motion
    over the period, the measure a run's probe applies; W the scenario's, else the identity): zero
    to rounding for an affine plant whose mapped outputs are its full state. ``offset`` is d:
    zero to rounding for a linear plant.
    """

    A: np.ndarray
    B: np.ndarray
    Ts: float
    fit_error: float
    samples: int
    condition: float = float("nan")  # of the scaled regressors [X U 1]; large means barely determined
    offset: np.ndarray | None = None
    around: np.ndarray | None = None
    # how the mapped disturbance input enters, x+ = ... + Bw w (None: no disturbance mapped)
    Bw: np.ndarray | None = None
    # the measured outputs y = C x + output_offset, fitted where they are not mapped states
    # (else C picks them among the states, exactly); output_fit_error the relative residual
    C: np.ndarray | None = None
    output_offset: np.ndarray | None = None
    output_fit_error: float = 0.0

    def to_json(self) -> dict:
        n = self.A.shape[0]
        offset = np.zeros(n) if self.offset is None else self.offset
        around = np.zeros(n) if self.around is None else self.around
        return {
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "offset": offset.tolist(),
            "around": around.tolist(),
            "Ts": self.Ts,
            "fit_error": self.fit_error,
            "samples": self.samples,
            "condition": self.condition,
            "Bw": None if self.Bw is None else self.Bw.tolist(),
            "C": None if self.C is None else self.C.tolist(),
            "output_offset": None if self.output_offset is None else self.output_offset.tolist(),
            "output_fit_error": self.output_fit_error,
        }


#: The control periods of each of identify's excitation runs (the FMU's stop time covers them).
PERIODS = 60


def identify(
    plant: FMUPlant | IsolatedPlant,
    *,
    periods: int = PERIODS,
    runs: int = 6,
    seed: int = 0,
    state_scale=None,
    around=None,
    W=None,
    w_scale: float | None = None,
) -> Identification:
    """Excite the FMU with random ON/OFF commands held over each period (and, where the
    map has initial-state parameters, initial states at ``around``, the operating point,
    then random ones about it), sample the mapped state outputs at every period, and fit
    (A, B, offset) by least squares. The disturbance input (if mapped) is excited too, held
    over each period at a draw of N(0, ``w_scale``^2) (the scenario's sqrt(Q); default a
    tenth of the level span), from a generator of its own, so that Bw is fitted beside B.
    B is per unit of the input levels (the command's unit), Bw per unit of the disturbance."""
    rng = np.random.default_rng(seed)
    w_rng = np.random.default_rng([seed, 1])  # the disturbance's draws leave the commands' as they were
    mapped = plant.mapped
    levels = mapped.levels
    default = mapped.info.default_step
    if default is not None and not np.isclose(default, mapped.h, rtol=1e-9, atol=0.0):
        warn(
            f"{mapped.name}'s default experiment steps by {default:g} s; identifying with a communication "
            f"step of {mapped.h:g} s (set --step or [plant] step to change it)"
        )
    X, U, Xn, Y, D = [], [], [], [], []
    n = len(plant.spec.map.state)
    centre = np.zeros(n) if around is None else np.asarray(around, dtype=float)
    excite = bool(plant.spec.map.disturbance)
    spread = (w_scale if w_scale else 0.1 * abs(levels[1] - levels[0])) if excite else 0.0
    # Without a given scale, later runs start from random states the size of half the
    # response (about the operating point) that the first run reached.
    scale = None if state_scale is None else np.asarray(state_scale, dtype=float)
    for run in range(runs):
        if run == 1 and scale is None:
            scale = 0.5 * np.abs(np.array(Xn) - centre).max(axis=0)
        x0 = centre + (rng.normal(size=n) * scale if (plant.spec.map.initial_state and run) else 0.0)
        plant.start(x0)
        x = plant.state()
        for k in range(periods):
            bit = int(rng.integers(0, 2))
            w = float(w_rng.normal()) * spread
            plant.hold(k, bit, np.full(mapped.substeps, w))
            xn = plant.state()
            X.append(x)
            U.append([levels[bit]])
            D.append([w])
            Xn.append(xn)
            Y.append(plant.measured())
            x = xn
    result = _fit(np.array(X), np.array(U), np.array(Xn), plant, centre, W, np.array(D) if excite else None)
    return _with_outputs(result, np.array(Xn), np.array(Y, dtype=float), plant)


def _with_outputs(result: Identification, X: np.ndarray, Y: np.ndarray, plant) -> Identification:
    """C for the measured outputs ([plant.map] measured): the rows picking them among the
    states where they are states, else y = C x + d fitted by least squares over the samples
    (a sensor with a gain, a bias, or another quantity), with its relative residual."""
    from dataclasses import replace

    states, measured = list(plant.spec.map.state), list(plant.spec.map.measured)
    if all(m in states for m in measured):
        C = np.array([[1.0 if s == m else 0.0 for s in states] for m in measured])
        return replace(result, C=C, output_offset=np.zeros(len(measured)))
    Z = np.hstack([X, np.ones((len(X), 1))])
    Cd = _scaled_lstsq(Z, Y)
    resid = Y - Z @ Cd.T
    error = float(np.linalg.norm(resid) / max(np.linalg.norm(Y - Y.mean(axis=0)), 1e-300))
    C, d = Cd[:, :-1], Cd[:, -1]
    C[np.abs(C) <= 1e-12 * max(np.abs(C).max(initial=0.0), 1e-300)] = 0.0
    d[np.abs(d) <= 1e-12 * max(np.abs(Y).max(initial=0.0), 1e-300)] = 0.0
    return replace(result, C=C, output_offset=d, output_fit_error=error)


def _column_scales(Z: np.ndarray) -> np.ndarray:
    """Each regressor column's largest magnitude (1 for a zero column): dividing by them, states
    of very different size (rad vs rad/s) fit equally well."""
    col = np.abs(Z).max(axis=0)
    col[col == 0] = 1.0
    return col


def _scaled_lstsq(Z: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """The least-squares coefficients M of Y = Z M' (one row per output), on scaled columns."""
    col = _column_scales(Z)
    theta, *_ = np.linalg.lstsq(Z / col, Y, rcond=None)
    return (theta / col[:, None]).T


#: Above this condition number of the scaled regressors the fit is refused as degenerate.
MAX_CONDITION = 1e8


def _fit(X: np.ndarray, U: np.ndarray, Xn: np.ndarray, plant, around: np.ndarray, W=None, D=None) -> Identification:
    """Least squares for [A B d], refused when the data cannot determine it: collinear or
    constant states, or a command with no visible effect (B at the level of rounding). The
    regressors are taken about the operating point (x - x_op), which keeps them well scaled
    far from 0; d is then recovered for x itself."""
    n = X.shape[1]
    Z = np.hstack([X - around, U, *(() if D is None else (D,)), np.ones((len(X), 1))])
    condition = float(np.linalg.cond(Z / _column_scales(Z)))
    names = ", ".join(plant.spec.map.state)
    if not np.isfinite(condition) or condition > MAX_CONDITION:
        raise UserError(
            f"identify: the responses do not determine (A, B): the states ({names}) and the command are "
            f"collinear or constant (condition number {condition:.3g} > {MAX_CONDITION:g}); map independent "
            "states, or let the map set x(0) so that the runs start apart"
        )
    ABc = _scaled_lstsq(Z, Xn)  # x+ = A (x - x_op) + B u + c
    resid = Xn - Z @ ABc.T
    A, B, c = ABc[:, :n], ABc[:, n : n + 1], ABc[:, -1]
    Bw = None if D is None else ABc[:, n + 1 : n + 2]
    effect = np.abs(B * (U.max() - U.min())).max(initial=0.0)
    if effect <= 1e-9 * max(np.abs(Xn - around).max(initial=0.0), 1e-300):
        raise UserError(f"identify: the command has no visible effect on the states ({names}): B is zero to rounding")
    W = np.eye(n) if W is None else np.asarray(W, dtype=float)
    motion = (Xn - resid) - X  # the model's own motion over each period
    fit = float(np.sqrt(np.mean(model_error(resid, motion, W, B, plant.mapped.levels) ** 2)))
    offset = c - A @ around
    offset[np.abs(offset) <= 1e-12 * max(np.abs(Xn).max(initial=0.0), 1e-300)] = 0.0  # rounding, not an offset
    return Identification(
        A=A,
        B=B,
        Ts=plant.mapped.Ts,
        fit_error=fit,
        samples=len(X),
        condition=condition,
        offset=offset,
        around=around,
        Bw=Bw,
    )


def bare_fmu_plant(
    target: str | Path,
    *,
    Ts: float,
    levels=DEFAULT_LEVELS,
    step: float | None = None,
    command: str | None = None,
    state: tuple[str, ...] | None = None,
    initial_state: tuple[str, ...] | None = None,
    parameters: dict | None = None,
    inputs: dict | None = None,
    validation: str = "error",
    interface: str = "auto",
    measured: tuple[str, ...] | None = None,
    disturbance: str | None = None,
) -> IsolatedPlant:
    """An FMU (or model folder) without a scenario, mapped for identification.

    Names not given come from a model folder's ``plant.toml``; a bare .fmu needs the
    command input and the state outputs named. ``parameters`` and held ``inputs`` are
    written before initialisation, as ``[plant.parameters]`` and ``[plant.inputs]``;
    ``validation`` and ``interface`` are those of ``[plant]``; ``measured`` and
    ``disturbance`` those of ``[plant.map]`` (C and the output offset are fitted from the
    measured outputs, Bw from the disturbance input; default: the folder's own, else the
    first state and none).
    """
    path = Path(target).resolve()
    data = PlantData.read(path) if is_fmu_source_dir(path) else PlantData()
    command = command or data.map.get("command")
    state = state or data.map.get("state")
    if initial_state is None and (state is None or state == data.map.get("state")):
        initial_state = data.map.get("initial_state")
    if not command or not state:
        raise UserError(f"identify {target}: name the command input (--command) and the state outputs (--state)")
    state = (state,) if isinstance(state, str) else tuple(state)
    # the measured outputs: the folder's own (plant.toml), where its state is the one identified
    own = state == tuple(data.map.get("state") or ())
    measured = measured or (data.map.get("measured") if own else None)
    measured = (measured,) if isinstance(measured, str) else tuple(measured or state[:1])
    disturbance = disturbance or (data.map.get("disturbance") if own else None)  # excited, so that Bw is fitted
    if step is not None and Ts / step > MAX_STEPS_PER_PERIOD + 0.5:
        raise UserError(
            f"identify {target}: --step {step:g}: {Ts / step:.3g} FMU steps a period of --Ts {Ts:g} s, more than "
            f"the {MAX_STEPS_PER_PERIOD} a period may take"
        )
    try:
        spec = PlantSpec(
            fmu=str(path),
            step=step or Ts / 10,
            map=PlantMap(
                command=command, measured=measured, state=state, initial_state=initial_state, disturbance=disturbance
            ),
            parameters=dict(parameters or {}),
            inputs=dict(inputs or {}),
            validation=validation,
            interface=interface,
            data=data,
        )
    except FieldError as exc:
        flag = {"parameters": "param", "inputs": "input"}.get(exc.field, exc.field)
        raise UserError(f"identify {target}: --{flag}: {message_of(exc)}") from None
    try:
        return IsolatedPlant(map_fmu(spec, None, Ts=Ts, levels=levels).ending_after(PERIODS))
    except PlantError as exc:  # there is no scenario: name identify's own options
        raise PlantError(_in_options(str(exc))) from None


#: How the check's messages name a scenario's keys, and the identify options they come from.
_OPTIONS = {
    "the scenario's [plant] table": "identify's options",
    "[plant.parameters]": "--param",
    "[plant.inputs]": "--input",
    "[plant.map] initial_state": "--initial-state",
    "[plant.map] command": "--command",
    "[plant.map] state": "--state",
    '[plant] validation = "warn"': "--validation warn",
}


def _in_options(message: str) -> str:
    for key, option in _OPTIONS.items():
        message = message.replace(key, option)
    return message
