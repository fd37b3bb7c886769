"""The figures of ``onoff-cosim reproduce``: Figs. 3-11 of Section V and the energy trade-off."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from onoff_cosim.controller.objective import full_state_objective, reduced_objective, reduced_objective_batch
from onoff_cosim.controller.openloop import open_loop_plan
from onoff_cosim.controller.updates import tail_residual
from onoff_cosim.plant_fmu import atomic_path

__all__ = [
    "bruteforce_figure",
    "close_figure",
    "energy_figure",
    "heatmap_figure",
    "lookup_table_figure",
    "response_figures",
    "save_figure",
    "section_v_figures",
    "single_measurement_figures",
]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path, *, close: bool = True) -> str:
    """Write *fig* as a PNG atomically (and close it); the file's name."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
    if close:
        _plt().close(fig)
    return path.name


def close_figure(fig) -> None:
    """Release a figure kept open after saving."""
    _plt().close(fig)


def heatmap_figure(model, title: str, highlight=None):
    """The reduced objective of eq. (15) over every pair of measurement times (Figs. 7-8);
    the image's entry [j, i] is the pair (i, j). ``highlight``: (pair, marker, label)
    triples, drawn and named in a legend."""
    plt = _plt()
    N = model.N
    grid = np.full((N, N), np.nan)
    pairs = [(i, j) for i in range(N) for j in range(i + 1, N)]
    masks = np.zeros((len(pairs), N), dtype=bool)
    for r, (i, j) in enumerate(pairs):
        masks[r, [i, j]] = True
    for (i, j), v in zip(pairs, reduced_objective_batch(model, masks), strict=True):
        grid[j, i] = v
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    im = ax.imshow(grid, origin="lower", cmap="viridis")
    fig.colorbar(im, ax=ax, label="reduced objective, eq. (15)")
    for (i, j), mk, label in highlight or ():
        ax.plot(i, j, mk, ms=9, mfc="none", mew=2, label=f"{label}: ({i}, {j}), {grid[j, i]:.1f}")
    if highlight:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), fontsize=8, facecolor="0.6", framealpha=1)
    ax.set_xlabel("first measurement time $T_{l1}$")
    ax.set_ylabel("second measurement time $T_{l2}$")
    ax.set_title(title)
    return fig


def single_measurement_figures(smsu, full, seed: int, samples: int) -> dict:
    """Figs. 3-5: one measurement, partial (eq. 14) and full state (eq. 22 plus the tail residual)."""
    plt = _plt()
    steps = np.arange(smsu.N)
    ol = open_loop_plan(smsu).bits
    partial = [reduced_objective(smsu, (t,)) for t in steps]
    full_eq22 = np.array([full_state_objective(full, int(t)) for t in steps])
    rng = np.random.default_rng
    full_res = np.array(
        [tail_residual(full, ol, (int(t),), int(t), samples=min(samples, 1000), rng=rng(seed)).mean for t in steps]
    )
    figs = {}
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(steps, partial, "o-", label="partial measurement, eq. (14)")
    ax.plot(steps, full_eq22 + full_res, "s-", label="full state, eq. (22) + tail residual")
    ax.plot(steps, full_res, "^--", label="tail residual alone (input constraint)")
    ax.set_xlabel("measurement (= update) time")
    ax.set_ylabel("expected cost [(rad/s)$^2$]")
    ax.set_ylim(0, 800)
    ax.legend()
    ax.set_title("Fig. 3: full and partial measurements")
    figs["fig3"] = fig
    fig, ax = plt.subplots(figsize=(6, 4))
    sel = steps >= 8
    ax.plot(steps[sel], full_eq22[sel], "o-", label="eq. (22)")
    ax.plot(steps[sel], (full_eq22 + full_res)[sel], "s-", label="eq. (22) + Monte Carlo tail residual")
    ax.set_xlabel("measurement (= update) time $T_l$ [steps of Ts = %g ms]" % (smsu.Ts * 1e3))
    ax.set_ylabel("expected cost [(rad/s)$^2$]")
    ax.legend()
    ax.set_title("Fig. 4: full state, no noise")
    figs["fig4"] = fig
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(steps, partial, "o-", label="reduced objective, eq. (14)")
    best = int(np.argmin(partial))
    ax.axvline(best, color="gray", ls=":")
    ax.set_xlabel("measurement time $T_l$")
    ax.set_ylabel("reduced objective, eq. (14)")
    ax.set_title(f"Fig. 5: partial measurement (minimum at {best})")
    figs["fig5"] = fig
    return figs


def bruteforce_figure(bf, N: int):
    """Fig. 6: the Monte Carlo mean over every (measurement, update) pair."""
    plt = _plt()
    grid = np.full((N, N), np.nan)
    for ((tl,), (tu,)), (mean, _) in bf.grid.items():
        grid[tu, tl] = mean
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    im = ax.imshow(np.minimum(grid, 800), origin="lower", cmap="magma")
    fig.colorbar(im, ax=ax, label="Monte Carlo mean cost (clipped at 800)")
    (btl,), (btu,) = bf.best
    ax.plot(btl, btu, "wo", mfc="none", ms=10, mew=2)
    ax.set_xlabel("measurement time $T_l$")
    ax.set_ylabel("update time $T_u$")
    ax.set_title("Fig. 6: complete enumeration, SMSU")
    return fig


def section_v_figures(scen: dict, plans: dict, bf: dict, full_model, seed: int, samples: int) -> dict:
    """Figs. 3-10 from the row scenarios, their plans and the brute-force enumeration (not saved yet)."""
    smsu = scen["SMSU"].model
    high = plans["TMSU-high"]
    figs = single_measurement_figures(smsu, full_model, seed, samples)
    figs["fig6"] = bruteforce_figure(bf["SMSU"], smsu.N)
    figs["fig7"] = heatmap_figure(
        smsu, "Fig. 7: two measurement times", [(plans["TMSU"].measurement_times, "wo", "minimum, measured")]
    )
    figs["fig8"] = heatmap_figure(
        scen["TMSU-high"].model,
        "Fig. 8: two measurements, Q = 50",
        [
            (high.schedule.times, "ws", "minimum of eq. (15)"),
            (high.measurement_times, "ro", "one step earlier, measured"),
        ],
    )
    figs.update(response_figures(scen, plans, seed, samples))
    return figs


def _fig9_sample(opened, c1, c2, xd, seed: int, pool: int) -> tuple[int, str]:
    """The sample Figs. 9-10 show, chosen as the paper describes its own: one of the worst
    open-loop runs, where feedback helps and two measurements help more.

    Among the worst tenth of ``pool`` open-loop runs (by cost), the worst one whose final
    error is smaller with one measurement than open loop, and smaller again with two, in
    both states; if none qualifies, the worst open-loop run. Returns the sample and how it
    was chosen, for the title.
    """
    from ..campaign.runner import sample_seed

    runs = [opened.run(sample_seed(seed, i), log=False) for i in range(pool)]
    worst_first = np.argsort([r.cost for r in runs])[::-1][: max(1, pool // 10)]
    for rank, i in enumerate(worst_first, start=1):
        closed = [c.run(sample_seed(seed, int(i)), log=False).final_state for c in (c1, c2)]
        errors = [np.abs(x - xd) for x in (runs[i].final_state, *closed)]
        if np.all(errors[0] > errors[1]) and np.all(errors[1] > errors[2]):
            return int(i), f"open-loop rank {rank} of {pool}; two measurements beat one in both states"
    return int(worst_first[0]), f"worst open loop of {pool}"


def response_figures(scen, plans, seed: int, samples: int) -> dict:
    """Figs. 9-10: a sample chosen as in :func:`_fig9_sample` on the FMU, nominal vs open vs closed loop."""
    from ..campaign.runner import sample_seed
    from ..config.plans import open_loop_plan_of
    from ..sim.master import CoSimulation

    plt = _plt()
    sc, sc2 = scen["SMSU"], scen["TMSU"]
    p, p2 = plans["SMSU"], plans["TMSU"]
    with CoSimulation(sc, open_loop_plan_of(p)) as opened, CoSimulation(sc, p) as c1, CoSimulation(sc2, p2) as c2:
        worst, how = _fig9_sample(opened, c1, c2, sc.model.xd, seed, min(samples, 300))
        o, r1, r2 = (c.run(sample_seed(seed, worst)) for c in (opened, c1, c2))
        units = [opened.mapped.info.variable(s).unit or "" for s in sc.plant.map.state]
    figs = {}
    t = np.arange(sc.model.N + 1) * sc.model.Ts * 1e3
    for i, (name, unit) in enumerate(zip(sc.plant.map.state[:2], units, strict=False)):
        fig_no = 9 + i
        fig, ax = plt.subplots(figsize=(6.5, 4))
        ax.plot(t, o.nominal[:, i], "-", color="k", label="nominal (no disturbance)")
        for res, style, label in (
            (o, "--", "open loop"),
            (r1, ":", f"one measurement {tuple(p.measurement_times)}"),
            (r2, "-.", f"two measurements {tuple(p2.measurement_times)}"),
        ):
            ft = np.r_[0.0, np.asarray(res.log.fine_time)] * 1e3
            fx = np.r_[res.log.true_state[0][i], np.asarray(res.log.fine_state)[:, i]]
            ax.plot(ft, fx, style, label=label)
        ax.axhline(sc.model.xd[i], color="gray", lw=0.8)
        ax.set_xlabel("time [ms]")
        ax.set_ylabel(f"{name} [{unit}]")
        ax.set_title(f"Fig. {fig_no}: {name}, sample {worst} ({how}), FMU plant", fontsize=9)
        ax.legend(fontsize=8)
        figs[f"fig{fig_no}"] = fig
    return figs


def lookup_table_figure(lut):
    """Fig. 11: (a) the partition of the measured value into stored sequences, each sub-range's
    bar as high as the probability that the measurement falls in it (as in the paper), and
    (b) the probability that the optimal update is stored against the number stored."""
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    edges = np.concatenate([[lut.y_range[0]], lut.breakpoints, [lut.y_range[1]]])
    prob = lut.interval_probability
    heights = prob if prob is not None else np.full(len(lut.index), 1.0 / len(lut.index))
    for j in range(len(lut.index)):
        seq = lut.sequences[lut.index[j]]
        width = edges[j + 1] - edges[j]
        a.bar(edges[j], heights[j], width=width, align="edge", color=f"C{lut.index[j] % 10}", edgecolor="k", lw=0.5)
        if heights[j] >= 0.02:
            label = "".join(map(str, seq)) + (f"  {100 * heights[j]:.0f}%" if prob is not None else "")
            a.text(edges[j] + width / 2, heights[j], label, rotation=90, ha="center", va="bottom", fontsize=7)
    a.set_ylim(0, 1.3 * max(heights))
    a.set_xlabel(f"measured angle y({lut.measure_step}) [rad]")
    a.set_ylabel("probability of the sub-range" if prob is not None else "sub-ranges (probabilities not stored)")
    a.set_title(f"Fig. 11a: partition, update at {lut.update_step} ({len(lut.sequences)} of {2**lut.n_bits} stored)")
    cov = lut.coverage()
    b.step(np.arange(1, len(cov) + 1), cov, where="post")
    b.set_xlabel("number of update sequences stored")
    b.set_ylabel("probability the optimal update is stored")
    b.set_ylim(0, 1.02)
    b.set_title("Fig. 11b: coverage")
    return fig


def energy_figure(energy: dict):
    """Expected error against the energy of a motion, a = 0..5 measurements (beyond the paper)."""
    plt = _plt()
    rows = energy["sensing_energy"]
    fig, ax = plt.subplots(figsize=(6, 4))
    x = [r["total_J"] * 1e9 for r in rows]
    y = [r["mean_cost"] for r in rows]
    ax.errorbar(x, y, yerr=[2 * r["stderr"] for r in rows], fmt="o-")
    for r, xi, yi in zip(rows, x, y, strict=True):
        ax.annotate(f"a = {r['measurements']}", (xi, yi), textcoords="offset points", xytext=(5, 5))
    ax.set_xlabel("energy of a motion: sensor + actuator [nJ]")
    ax.set_ylabel("expected final error [(rad/s)$^2$]")
    ax.set_title("Energy against error (beyond the paper)")
    return fig
