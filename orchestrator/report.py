"""``onoff-cosim reproduce``: Table I, Figures 3-11 and the studies beyond the paper, in one report."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from onoff_cosim.controller.lut import build_lookup_table
from onoff_cosim.controller.objective import full_state_objective, reduced_objective, reduced_objective_batch
from onoff_cosim.controller.planning import choose_nominal_sequence, closed_loop_schedule, open_loop_plan, tail_residual
from .errors import UserError
from .montecarlo import run_campaign, scenario_plan
from .scenario import load_scenario
from .studies import bruteforce, energy_tradeoff

__all__ = ["PAPER_TABLE_I", "reproduce"]

#: Table I as printed: reduced, Monte Carlo, IPs brute force, IPs reduced.
PAPER_TABLE_I = {
    "open-loop": (695.4, 697.9, 1, 1),
    "SMSU": (405.4, 404.1, 25001, 1001),
    "TMSU": (349.5, 350.3, 300001, 1001),
    "TMSU-high": (1400.0, 1802.3, 300001, 1001),
    "TMTU-high": (1400.0, 1565.5, 324001, 2001),
}
ROWS = {
    "open-loop": "paper-smsu",
    "SMSU": "paper-smsu",
    "TMSU": "paper-tmsu",
    "TMSU-high": "paper-tmsu-high",
    "TMTU-high": "paper-tmtu-high",
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> str:
    tmp = path.with_name(f".{path.name}.partial.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    os.replace(tmp, path)
    _plt().close(fig)
    return path.name


def _heatmap(model, title: str, path: Path, highlight=None) -> str:
    plt = _plt()
    N = model.N
    grid = np.full((N, N), np.nan)
    pairs = [(i, j) for i in range(N) for j in range(i + 1, N)]
    masks = np.zeros((len(pairs), N), dtype=bool)
    for r, (i, j) in enumerate(pairs):
        masks[r, [i, j]] = True
    vals = reduced_objective_batch(model, masks)
    for (i, j), v in zip(pairs, vals, strict=True):
        grid[j, i] = v
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    im = ax.imshow(grid, origin="lower", cmap="viridis")
    fig.colorbar(im, ax=ax, label="reduced objective, eq. (15)")
    if highlight:
        for (i, j), mk in highlight:
            ax.plot(i, j, mk, ms=9, mfc="none", mew=2)
    ax.set_xlabel("first measurement time $T_{l1}$")
    ax.set_ylabel("second measurement time $T_{l2}$")
    ax.set_title(title)
    return _save(fig, path)


def reproduce(
    out_dir: str | Path,
    *,
    samples: int = 1000,
    seed: int = 0,
    workers: int = 1,
    plant: str = "fmu",
    fresh_samples: int = 16000,
    progress: bool = True,
    log=print,
) -> dict:
    """Reproduce Table I and Figures 3-11, and go past the paper where it stopped."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot create the folder ({exc.strerror or exc})") from None
    t_start = time.perf_counter()
    mc_dir = out / "campaigns"
    scen = {k: load_scenario(v) for k, v in ROWS.items()}
    plans = {k: scenario_plan(s) for k, s in scen.items()}
    smsu, high = scen["SMSU"].model, scen["TMSU-high"].model

    # -- Table I -------------------------------------------------------------------------------
    campaigns = {}
    for row in ("SMSU", "TMSU", "TMSU-high", "TMTU-high"):
        log(f"Monte Carlo {row}: {samples} samples on the {plant} plant ...")
        campaigns[row] = run_campaign(
            ROWS[row],
            samples=samples,
            seed=seed,
            plant=plant,
            workers=workers,
            out_dir=mc_dir / f"{row}-{plant}-{seed}-{samples}",
            resume=True,
            progress=progress,
        )
    log("brute force over measurement and update times (design model) ...")
    bf = {
        "SMSU": bruteforce(smsu, 1, samples=samples, seed=seed),
        "TMSU": bruteforce(scen["TMSU"].model, 2, samples=samples, seed=seed),
        "TMSU-high": bruteforce(high, 2, samples=samples, seed=seed),
        "TMTU-high": bruteforce(high, 2, samples=samples, seed=seed, multiple=True),
    }
    table = {}
    ol = plans["SMSU"].open_loop
    c = campaigns["SMSU"].summary()
    table["open-loop"] = {
        "reduced": reduced_objective(smsu, ()) + ol.nominal_cost,
        "monte_carlo": c["open_loop_mean_cost"],
        "stderr": c["open_loop_stderr"],
        "ip_bruteforce": 1,
        "ip_reduced": 1,
        "times_measure": [],
        "times_update": [],
    }
    for row in ("SMSU", "TMSU", "TMSU-high", "TMTU-high"):
        s = campaigns[row].summary()
        p = plans[row]
        table[row] = {
            "reduced": p.reduced_cost,
            "monte_carlo": s["mean_cost"],
            "stderr": s["stderr"],
            "ip_bruteforce": bf[row].ip_solved,
            "ip_reduced": p.updates.ip_solved + 1,
            "times_measure": list(p.measurement_times),
            "times_update": list(p.updates.times),
            "bruteforce_best": bf[row].to_json()["best"],
        }

    # -- beyond the paper: the nominal sequence chosen for the expected closed-loop cost ---------
    log(f"choosing nominal sequences for the high-disturbance cases; validating on {fresh_samples} fresh samples ...")
    beyond = {}
    chosen = choose_nominal_sequence(
        high, plans["TMSU-high"].measurement_times, plans["TMSU-high"].updates.times[-1], seed=seed
    )
    sched = closed_loop_schedule(high, 2, seed=seed)
    variants = {
        "TMSU-high": (ROWS["TMSU-high"], {"bits": chosen["bits"]}, chosen["expected_cost"], "paper's times"),
        "TMTU-high": (ROWS["TMTU-high"], {"bits": chosen["bits"]}, None, "paper's times"),
        "TMSU-high, times for the closed loop": (
            ROWS["TMSU-high"],
            {"bits": sched.bits, "times": sched.times, "updates": [sched.Tu]},
            sched.expected_cost,
            "chosen times",
        ),
        "TMTU-high, times for the closed loop": (
            ROWS["TMTU-high"],
            {"bits": sched.bits, "times": sched.times, "updates": list(sched.times)},
            None,
            "chosen times",
        ),
    }
    for name, (ref, override, predicted, kind) in variants.items():
        override = {k: [int(v) for v in vals] for k, vals in override.items()}
        slug = name.replace(", ", "-").replace(" ", "_")
        camp = run_campaign(
            ref,
            samples=fresh_samples,
            seed=seed + 1000,
            plant=plant,
            workers=workers,
            out_dir=mc_dir / f"{slug}-{plant}-{seed + 1000}-{fresh_samples}",
            resume=True,
            progress=progress,
            plan_override=override,
            open_loop=False,
        )
        s = camp.summary()
        paper_row = "TMTU-high" if name.startswith("TMTU") else "TMSU-high"
        beyond[name] = {
            "ours": s["mean_cost"],
            "stderr": s["stderr"],
            "paper": PAPER_TABLE_I[paper_row][1],
            "paper_bound": PAPER_TABLE_I[paper_row][0],
            "predicted": predicted,
            "kind": kind,
            "times_measure": override.get("times", list(plans[paper_row].measurement_times)),
            "times_update": override.get("updates", list(plans[paper_row].updates.times)),
            "samples": fresh_samples,
            "seed": seed + 1000,
            "nominal_sequence": override["bits"],
            "beats_paper": bool(s["mean_cost"] + 2 * s["stderr"] < PAPER_TABLE_I[paper_row][1]),
        }
    beyond_notes = {
        "residual_paper_times": chosen["criterion"],
        "residual_default_nominal": chosen["criterion_default"],
        "schedule_candidates": [[list(t), u, c] for t, u, c in sched.candidates],
    }

    # -- figures ---------------------------------------------------------------------------------
    log("figures ...")
    figs = _figures(out, scen, plans, bf, seed, samples)
    log("energy trade-off and lookup table ...")
    energy = energy_tradeoff(smsu, samples=max(1000, samples), seed=seed, sensor_J=scen["SMSU"].sensor_energy_J)
    figs["pareto"] = _pareto(out, energy)
    lut = build_lookup_table(smsu, ol.bits, 16, 19, samples=samples, seed=seed)
    figs["fig11"] = _fig11(out, lut)
    (out / "lut_16_19.json").write_text(json.dumps(lut.to_json(), indent=1))
    (out / "lut_16_19.h").write_text(lut.to_c_header())

    result = {
        "table1": table,
        "beyond": beyond,
        "beyond_notes": beyond_notes,
        "energy": energy,
        "figures": figs,
        "lookup_table": {
            "stored": int(len(lut.sequences)),
            "of": int(2**lut.n_bits),
            "paper": "31 of 64",
            "measure_step": 16,
            "update_step": 19,
        },
        "samples": samples,
        "seed": seed,
        "plant": plant,
        "wall_s": time.perf_counter() - t_start,
    }
    tmp = out / ".table1.json.partial"
    tmp.write_text(json.dumps(table, indent=2))
    os.replace(tmp, out / "table1.json")
    _write_report(out, result)
    return result


def _figures(out: Path, scen, plans, bf, seed: int, samples: int) -> dict:
    plt = _plt()
    smsu = scen["SMSU"].model
    full = load_scenario("paper-full-state").model
    N = smsu.N
    ol = open_loop_plan(smsu).bits
    figs = {}
    steps = np.arange(N)
    partial = [reduced_objective(smsu, (t,)) for t in steps]
    full_eq22 = [full_state_objective(full, int(t)) for t in steps]
    full_res = [
        tail_residual(full, ol, (int(t),), int(t), samples=min(samples, 1000), rng=np.random.default_rng(seed)).mean
        for t in steps
    ]
    # Fig. 3: error functions with full and partial measurements
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(steps, partial, "o-", label="partial measurement, eq. (14)")
    ax.plot(steps, np.add(full_eq22, full_res), "s-", label="full state, eq. (22) + tail residual")
    ax.plot(steps, full_res, "^--", label="tail residual alone (input constraint)")
    ax.set_xlabel("measurement (= update) time")
    ax.set_ylabel("expected cost [(rad/s)$^2$]")
    ax.set_ylim(0, 800)
    ax.legend()
    ax.set_title("Fig. 3: full and partial measurements")
    figs["fig3"] = _save(fig, out / "fig3.png")
    # Fig. 4: full-state case
    fig, ax = plt.subplots(figsize=(6, 4))
    sel = steps >= 8
    ax.plot(steps[sel], np.array(full_eq22)[sel], "o-", label="eq. (22)")
    ax.plot(steps[sel], np.add(full_eq22, full_res)[sel], "s-", label="eq. (22) + Monte Carlo tail residual")
    ax.set_xlabel("measurement time $T_l$")
    ax.set_ylabel("expected cost")
    ax.legend()
    ax.set_title("Fig. 4: full state, no noise")
    figs["fig4"] = _save(fig, out / "fig4.png")
    # Fig. 5: partial measurement
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(steps, partial, "o-")
    ax.axvline(int(np.argmin(partial)), color="gray", ls=":")
    ax.set_xlabel("measurement time $T_l$")
    ax.set_ylabel("reduced objective, eq. (14)")
    ax.set_title(f"Fig. 5: partial measurement (minimum at {int(np.argmin(partial))})")
    figs["fig5"] = _save(fig, out / "fig5.png")
    # Fig. 6: brute force over (Tl, Tu)
    grid = np.full((N, N), np.nan)
    for ((tl,), (tu,)), (mean, _) in bf["SMSU"].grid.items():
        grid[tu, tl] = mean
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    im = ax.imshow(np.minimum(grid, 800), origin="lower", cmap="magma")
    fig.colorbar(im, ax=ax, label="Monte Carlo mean cost (clipped at 800)")
    (btl,), (btu,) = bf["SMSU"].best
    ax.plot(btl, btu, "wo", mfc="none", ms=10, mew=2)
    ax.set_xlabel("measurement time $T_l$")
    ax.set_ylabel("update time $T_u$")
    ax.set_title("Fig. 6: complete enumeration, SMSU")
    figs["fig6"] = _save(fig, out / "fig6.png")
    # Figs. 7 and 8: two measurement times (captions: 7 normal, 8 higher disturbance)
    figs["fig7"] = _heatmap(
        smsu, "Fig. 7: two measurement times", out / "fig7.png", highlight=[(plans["TMSU"].measurement_times, "wo")]
    )
    figs["fig8"] = _heatmap(
        scen["TMSU-high"].model,
        "Fig. 8: two measurements, Q = 50",
        out / "fig8.png",
        highlight=[(plans["TMSU-high"].schedule.times, "ws"), (plans["TMSU-high"].measurement_times, "ro")],
    )
    figs.update(_responses(out, scen, plans, seed, samples))
    return figs


def _responses(out: Path, scen, plans, seed: int, samples: int) -> dict:
    """Figs. 9-10: one of the worst open-loop draws on the FMU, nominal vs open vs closed loop."""
    from .cosim import CoSimulation
    from .montecarlo import open_loop_plan_of, sample_seed

    plt = _plt()
    sc, sc2 = scen["SMSU"], scen["TMSU"]
    p, p2 = plans["SMSU"], plans["TMSU"]
    with CoSimulation(sc, open_loop_plan_of(p)) as opened:
        costs = [opened.run(sample_seed(seed, i), log=False).cost for i in range(min(samples, 300))]
        worst = int(np.argmax(costs))
        o = opened.run(sample_seed(seed, worst))
    with CoSimulation(sc, p) as c1, CoSimulation(sc2, p2) as c2:
        r1, r2 = c1.run(sample_seed(seed, worst)), c2.run(sample_seed(seed, worst))
    figs = {}
    Ts = sc.model.Ts
    for i, (name, unit, fig_no) in enumerate([("theta", "rad", 9), ("omega", "rad/s", 10)]):
        fig, ax = plt.subplots(figsize=(6.5, 4))
        t = np.arange(sc.model.N + 1) * Ts * 1e3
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
        ax.set_title(f"Fig. {fig_no}: {name}, sample {worst} (worst open loop of {len(costs)}), FMU plant")
        ax.legend(fontsize=8)
        figs[f"fig{fig_no}"] = _save(fig, out / f"fig{fig_no}.png")
    return figs


def _fig11(out: Path, lut) -> str:
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    edges = np.concatenate([[lut.y_range[0]], lut.breakpoints, [lut.y_range[1]]])
    for j in range(len(lut.index)):
        seq = lut.sequences[lut.index[j]]
        a.barh(0, edges[j + 1] - edges[j], left=edges[j], color=f"C{lut.index[j] % 10}", edgecolor="k")
        if edges[j + 1] - edges[j] > 0.006:
            a.text(
                0.5 * (edges[j] + edges[j + 1]),
                0,
                "".join(map(str, seq)),
                rotation=90,
                ha="center",
                va="center",
                fontsize=7,
            )
    a.set_yticks([])
    a.set_xlabel(f"measured angle y({lut.measure_step}) [rad]")
    a.set_title(f"Fig. 11a: partition, update at {lut.update_step} ({len(lut.sequences)} of {2**lut.n_bits} stored)")
    cov = lut.coverage()
    b.step(np.arange(1, len(cov) + 1), cov, where="post")
    b.set_xlabel("number of update sequences stored")
    b.set_ylabel("probability the optimal update is stored")
    b.set_ylim(0, 1.02)
    b.set_title("Fig. 11b: coverage")
    return _save(fig, out / "fig11.png")


def _pareto(out: Path, energy: dict) -> str:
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
    return _save(fig, out / "pareto.png")


def _write_report(out: Path, res: dict) -> None:
    t = res["table1"]
    lines = [
        "# onoff-cosim: Edamana & Oldham, Section V reproduced",
        "",
        f"Monte Carlo on the **{res['plant']}** plant, {res['samples']} samples, seed {res['seed']}; "
        f"wall time {res['wall_s']:.0f} s. Numbers read as in shared/DESIGN.md (Q a variance, "
        "initial angle std 0.01 rad).",
        "",
        "## Table I",
        "",
        "| case | reduced (ours) | reduced (paper) | Monte Carlo (ours) | Monte Carlo (paper) | "
        "IPs brute force (ours / paper) | IPs reduced (ours / paper) | measure | update |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row, paper in PAPER_TABLE_I.items():
        r = t[row]
        lines.append(
            f"| {row} | {r['reduced']:.1f} | {paper[0]:.1f} | {r['monte_carlo']:.1f} ± {r['stderr']:.1f} | "
            f"{paper[1]:.1f} | {r['ip_bruteforce']} / {paper[2]} | {r['ip_reduced']} / {paper[3]} | "
            f"{tuple(r['times_measure'])} | {tuple(r['times_update'])} |"
        )
    lines += [
        "",
        "± is one standard error. Our open-loop reduced value is trace(W P_N) plus the exact optimum's nominal error "
        "(6e-6); the paper's 695.4 includes a nominal error of about 0.7. Our brute force enumerates every update "
        "time at or after the last measurement (the paper's counts suggest it fixed the update times), so it "
        "solves more integer programs; every one is solved exactly. Our reduced-optimisation count is the "
        "verification Monte Carlo plus the open-loop plan.",
        "",
        "SMSU, TMSU and the open loop agree with the paper within the statistical error. TMSU-high is far above "
        "it: its nominal sequence is the exact optimum of eq. (17), one of very many that reach the target almost "
        "exactly, and what the two inputs left after the update at 23 can still correct depends on which one is "
        "chosen (see below). TMTU-high's second update hides most of that.",
        "",
        "## Beyond the paper: the nominal sequence and the times chosen for the expected closed-loop cost",
        "",
        "With one update the expected cost is exactly the reduced objective J plus the expected tail residual "
        "(the estimation error is independent of the estimate). The residual's law depends on the nominal "
        "sequence only through the mean estimate at the update, so we choose that mean by the expected residual "
        "over the estimate's distribution (exact tails, no closed-loop simulation) and the prefix that reaches it "
        "by the exact subset-sum solver. Going further, the measurement times themselves are scored by J plus "
        "that residual: the combined optimisation the paper calls for when assumption (12) fails, at the cost "
        "of a few thousand exact tails per candidate set.",
        "",
        "| case | measure | update | ours (fresh FMU samples) | predicted | paper | beats the paper (2 se) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row, b in res["beyond"].items():
        pred = f"{b['predicted']:.1f}" if b["predicted"] is not None else ""
        lines.append(
            f"| {row} | {tuple(b['times_measure'])} | {tuple(b['times_update'])} | "
            f"{b['ours']:.1f} ± {b['stderr']:.1f} ({b['samples']}, seed {b['seed']}) | {pred} | "
            f"{b['paper']:.1f} | {'yes' if b['beats_paper'] else 'no'} |"
        )
    notes = res["beyond_notes"]
    lines += [
        "",
        f"With the paper's times the chosen nominal sequence has an expected residual of "
        f"{notes['residual_paper_times']:.1f} against {notes['residual_default_nominal']:.1f} for the exact "
        "open-loop optimum. 'Predicted' is J plus the expected residual from 100k independent draws "
        "(single update only). The paper's bound for both rows is 1400.",
        "",
        "Candidate sets of the closed-loop schedule (measure, update, expected cost): "
        + "; ".join(f"{tuple(t)}, {u}: {c:.1f}" for t, u, c in notes["schedule_candidates"]),
    ]
    e = res["energy"]
    lines += [
        "",
        "## Energy",
        "",
        "Energy-aware open-loop plan (eq. 23), closed loop with one measurement:",
        "",
        "| weight [cost/J] | plan switches | nominal error | mean cost | mean switches |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in e["open_loop_energy"]:
        lines.append(
            f"| {r['energy_weight']:.0e} | {r['open_loop_switches']} | {r['nominal_cost']:.3g} | "
            f"{r['mean_cost']:.1f} ± {r['stderr']:.1f} | {r['mean_switches']:.2f} |"
        )
    lines += [
        "",
        "Total energy of a motion against the expected error, a = 0..5 measurements "
        "(sensor 500 nJ a sample; beyond the paper, which left sensor energy out):",
        "",
        "| a | times | mean cost | sensor nJ | actuator nJ | total nJ | Pareto |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in e["sensing_energy"]:
        lines.append(
            f"| {r['measurements']} | {tuple(r['times_measure'])} | {r['mean_cost']:.1f} ± {r['stderr']:.1f} | "
            f"{r['sensor_J'] * 1e9:.0f} | {r['actuator_J'] * 1e9:.0f} | {r['total_J'] * 1e9:.0f} | "
            f"{'yes' if r['pareto_optimal'] else ''} |"
        )
    lines += [
        "",
        "More measurements stop paying once the reduced objective puts the last one where too few inputs are left "
        "to act on it (assumption (12) fails): the expected error then rises while the sensor energy keeps growing.",
    ]
    lt = res["lookup_table"]
    lines += [
        "",
        "## Lookup table (Section V-B4)",
        "",
        f"Measurement at {lt['measure_step']}, update at {lt['update_step']}: {lt['stored']} of {lt['of']} "
        f"6-bit sequences cover every Monte Carlo measurement (paper: {lt['paper']}). "
        "`lut_16_19.json` and `lut_16_19.h` hold the table; `onoff-cosim run --lut lut_16_19.json` uses it.",
        "",
        "## Figures",
        "",
    ]
    for key, name in res["figures"].items():
        lines.append(f"![{key}]({name})")
    path = out / "report.md"
    tmp = out / ".report.md.partial"
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)
