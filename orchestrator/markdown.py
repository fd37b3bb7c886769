"""``report.md`` of ``onoff-cosim reproduce``: ours and the paper's numbers side by side."""

from __future__ import annotations

from pathlib import Path

from onoff_cosim.plant_fmu import atomic_write

__all__ = ["PAPER_TABLE_I", "table1_markdown", "write_report"]

#: Table I as printed: reduced, Monte Carlo, IPs brute force, IPs reduced.
PAPER_TABLE_I = {
    "open-loop": (695.4, 697.9, 1, 1),
    "SMSU": (405.4, 404.1, 25001, 1001),
    "TMSU": (349.5, 350.3, 300001, 1001),
    "TMSU-high": (1400.0, 1802.3, 300001, 1001),
    "TMTU-high": (1400.0, 1565.5, 324001, 2001),
}


def table1_markdown(res: dict) -> list[str]:
    """The title and Table I, ours beside the paper's, as markdown lines."""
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
    return lines + [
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
    ]


def _beyond(res: dict) -> list[str]:
    lines = [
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
        "| case | measure | update | nominal bits | ours (fresh FMU samples) | predicted | paper | "
        "beats the paper (2 se) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row, b in res["beyond"].items():
        pred = f"{b['predicted']:.1f}" if b["predicted"] is not None else ""
        bits = "".join(str(int(v)) for v in b["nominal_sequence"])
        lines.append(
            f"| {row} | {tuple(b['times_measure'])} | {tuple(b['times_update'])} | `{bits}` | "
            f"{b['ours']:.1f} ± {b['stderr']:.1f} ({b['samples']}, seed {b['seed']}) | {pred} | "
            f"{b['paper']:.1f} | {'yes' if b['beats_paper'] else 'no'} |"
        )
    notes = res["beyond_notes"]
    return lines + [
        "",
        f"With the paper's times the chosen nominal sequence has an expected residual of "
        f"{notes['residual_paper_times']:.1f} against {notes['residual_default_nominal']:.1f} for the exact "
        "open-loop optimum. 'Predicted' is J plus the expected residual from 100k independent draws "
        "(single update only). The paper's bound for both rows is 1400.",
        "",
        "Candidate sets of the closed-loop schedule (measure, update, expected cost): "
        + "; ".join(f"{tuple(t)}, {u}: {c:.1f}" for t, u, c in notes["schedule_candidates"]),
    ]


def _energy(e: dict) -> list[str]:
    lines = [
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
    objective = e["sensing_energy"][-1].get("objective", "paper") if e["sensing_energy"] else "paper"
    if objective == "closed-loop":
        note = (
            "Each a is planned for the closed-loop cost (times, update and nominal sequence), so a measurement more "
            "never costs error; planned with the reduced objective instead, a fourth and fifth measurement land where "
            "too few inputs are left to act on them (assumption (12) fails) and the error rises."
        )
    else:
        note = (
            "Planned with the reduced objective: more measurements stop paying once it puts the last one where too "
            "few inputs are left to act on it (assumption (12) fails)."
        )
    return lines + ["", note]


def _lookup_and_figures(res: dict) -> list[str]:
    lt = res["lookup_table"]
    lines = [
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
    return lines + [f"![{key}]({name})" for key, name in res["figures"].items()]


def write_report(out: Path, res: dict) -> Path:
    """Write ``out/report.md`` from the result of :func:`onoff_cosim.orchestrator.report.reproduce`."""
    lines = table1_markdown(res) + _beyond(res) + _energy(res["energy"]) + _lookup_and_figures(res)
    return atomic_write(Path(out) / "report.md", "\n".join(lines) + "\n")
