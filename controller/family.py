"""Seeded families of generated plants, as scenario tables, for the planning benchmark and tests.

A member is a discrete design model x+ = A x + B u (eq. 1) with 2-4 states, its poles stable
(inside the unit circle), marginal (on it: an integrator) or unstable (outside), one measured
output, a target reachable by a binary sequence or beyond every one, and a range of W, Q and
R: the kinds of plant a user brings that the paper's leg is not. :func:`scenario_text` writes
the tables as a scenario file's TOML, so a member is planned through the real ``schedule``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["KINDS", "generated_plant", "plant_family", "scenario_text"]

#: Pole kinds, in the order a family cycles through them.
KINDS = ("stable", "marginal", "unstable")


def _poles(rng: np.random.Generator, n: int, kind: str) -> np.ndarray:
    """n real discrete poles: all inside the unit circle, or with one at 1 (marginal) or one
    beyond it (unstable), the others stable."""
    poles = rng.uniform(0.55, 0.97, n)
    if kind == "marginal":
        poles[0] = 1.0
    elif kind == "unstable":
        poles[0] = rng.uniform(1.01, 1.06)
    return poles


def generated_plant(seed: int, *, kind: str, n: int, N: int, measurements: int, reachable: bool) -> dict:
    """One member as scenario tables (``[model]``, ``[input]``, ``[noise]``, ``[task]``,
    ``[sensing]``, ``[planning]``, ``[plant.map]``), every number from ``seed``.

    A = V diag(poles) V^-1 with a well-conditioned random V; B scaled so that a sequence half ON
    moves the measured state by about one unit over the horizon; C measures one state. The
    target is the state a random binary sequence reaches from x0 = 0 (``reachable``: exactly
    reachable), or 3 times the all-ON state plus a unit offset (beyond every sequence). W has
    weights spread over four decades, Q (the input disturbance variance) and R (the sensor's)
    over three each."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    rng = np.random.default_rng(seed)
    V = np.eye(n) + 0.4 * rng.standard_normal((n, n))
    A = V @ np.diag(_poles(rng, n, kind)) @ np.linalg.inv(V)
    B = rng.standard_normal(n)
    powers = [np.linalg.matrix_power(A, N - 1 - k) for k in range(N)]
    half = sum(P @ B for P in powers[::2])
    B = B / max(abs(half[0]), 1e-3 * np.abs(half).max(initial=1e-300), 1e-300)
    cols = np.array([P @ B for P in powers])
    bits = rng.integers(0, 2, N)
    xd = cols.T @ bits if reachable else 3.0 * cols.sum(axis=0) + 1.0
    W = np.diag(10.0 ** rng.uniform(-2, 2, n))
    W[0, 0] = max(W[0, 0], 1.0)
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    names = [f"x{i + 1}" for i in range(n)]
    return {
        "scenario": {"description": f"generated: {n} states, {kind}, {'reachable' if reachable else 'unreachable'}"},
        "model": {"Ts": 0.01, "A": A.tolist(), "B": B.tolist(), "C": C.tolist()},
        "input": {"levels": [0.0, 1.0]},
        "noise": {
            "Q": float(10.0 ** rng.uniform(-4, -1)),
            "R": float(10.0 ** rng.uniform(-5, -2)),
            "P0": np.diag(10.0 ** rng.uniform(-4, -2, n)).tolist(),
        },
        "task": {"N": N, "xd": np.asarray(xd, dtype=float).tolist(), "W": W.tolist()},
        "sensing": {"measurements": measurements},
        "planning": {"objective": "closed-loop"},
        "plant.map": {"state": names, "initial_state": [f"{s}_start" for s in names], "measured": names[:1]},
    }


def plant_family(seed: int, count: int, *, horizons=(20, 30, 40)) -> list[tuple[str, dict]]:
    """``count`` members (name, tables): states cycling 2, 3, 4, pole kinds through
    :data:`KINDS`, one target in three beyond reach, one or two measurements, the horizon
    drawn from ``horizons``; member i from the seed (seed, i)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        n, kind, reachable = 2 + i % 3, KINDS[(i // 3) % 3], i % 3 != 2
        N, a = int(rng.choice(horizons)), 1 + int(rng.integers(0, 2))
        name = f"gen{i:02d}-n{n}-{kind}-{'reach' if reachable else 'unreach'}-N{N}-a{a}"
        member_seed = int(np.random.SeedSequence([seed, i]).generate_state(1)[0])
        out.append((name, generated_plant(member_seed, kind=kind, n=n, N=N, measurements=a, reachable=reachable)))
    return out


def _value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else str(v)


def scenario_text(tables: dict) -> str:
    """The tables as TOML (strings, numbers, Booleans and nested lists: what a member holds)."""
    return "".join(
        f"[{name}]\n" + "".join(f"{key} = {_value(v)}\n" for key, v in table.items()) for name, table in tables.items()
    )
