"""``report.md`` of ``onoff-cosim reproduce``: ours and the paper's numbers side by side."""

from __future__ import annotations

import math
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


def _stage_text(res: dict) -> list[str]:
    """Each stage's wall and CPU seconds (this process and the processes that ended in it)."""
    cpu = res.get("stage_cpu_s", {})
    return [f"{name} {sec:.0f} s, CPU {cpu.get(name, math.nan):.0f} s" for name, sec in res.get("stage_s", {}).items()]


def table1_markdown(res: dict) -> list[str]:
    """The title and Table I, ours beside the paper's, as markdown lines."""
    t = res["table1"]
    lines = [
        "# onoff-cosim: Edamana & Oldham, Section V reproduced",
        "",
        f"Monte Carlo on the **{res['plant']}** plant, {res['samples']} samples a row, seed {res['seed']}, paired "
        "across rows (sample i draws the same random numbers in every row); "
        f"wall time {res['wall_s']:.0f} s. Numbers read as in docs/paper-readings.md (Q a variance, "
        "initial angle std 0.01 rad).",
        "",
        "Stages (wall time, CPU time): " + "; ".join(_stage_text(res)) + ".",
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
    paired = [
        f"{row} − {r['paired_difference']['minus']}: {r['paired_difference']['mean']:+.1f} ± "
        f"{r['paired_difference']['stderr']:.1f}"
        for row, r in t.items()
        if "paired_difference" in r
    ]
    return lines + [
        "",
        "Paired differences between rows (same draws, one standard error): " + "; ".join(paired) + ".",
        "",
        "± is one standard error. Our open-loop reduced value is trace(W P_N) plus the exact optimum's nominal error "
        "(6e-6); the paper's 695.4 includes a nominal error of about 0.7. Our brute force enumerates every update "
        "time at or after the last measurement (the paper's counts suggest it fixed the update times), so it "
        "solves more integer programs; every one is solved exactly. Our reduced-optimisation count is the "
        "verification Monte Carlo plus the open-loop plan.",
        "",
        _agreement(t),
    ]


def _agreement(t: dict) -> str:
    """Which Monte Carlo means agree with the paper's within two standard errors, said from the numbers."""
    z = {row: (t[row]["monte_carlo"] - paper[1]) / t[row]["stderr"] for row, paper in PAPER_TABLE_I.items()}
    near = [row for row, v in z.items() if abs(v) <= 2]
    far = [f"{row} ({v:+.1f} se)" for row, v in z.items() if abs(v) > 2]
    text = (", ".join(near) or "No row") + " agree with the paper's Monte Carlo within two standard errors"
    text += ("; " + ", ".join(far) + (" does not." if len(far) == 1 else " do not.")) if far else "."
    if abs(z["TMSU-high"]) > 2:
        text += (
            " TMSU-high's nominal sequence is the exact optimum of eq. (17), one of very many that reach the target "
            "almost exactly, and what the two inputs left after the update at 23 can still correct depends on which "
            "one is chosen (see 'Beyond the paper'); the paper's sequence was another."
        )
    return text


def _bruteforce(res: dict) -> list[str]:
    """The brute force's best point, re-run on fresh paired draws against the row's own point."""
    lines = [
        "",
        "## Brute force against the reduced optimisation (Fig. 6)",
        "",
        "The grid is searched on a few draws (the paper used 1000), and the smallest of hundreds of noisy means is "
        "biased low, so the grid's best five points and the row's own point run again on fresh common draws. "
        "'Better' means better than the row's point by more than two paired standard errors.",
        "",
        "| case | grid best (grid samples) | best on fresh draws | row's point | best − row's point | "
        "significantly better |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for row, r in res["table1"].items():
        b = r.get("bruteforce_best")
        if not b:
            continue
        g, own = b["grid_best"], res["checks"][row]["reference"]
        same = b["times_measure"] == own["times_measure"] and b["times_update"] == own["times_update"]
        diff = (
            "the row's point is best" if same else f"{b['difference_to_reference']:+.1f} ± {b['difference_stderr']:.1f}"
        )
        lines.append(
            f"| {row} | {_pt(g)}: {g['mean_cost']:.1f} ± {g['stderr']:.1f} ({b['grid_samples']}) | "
            f"{_pt(b)}: {b['mean_cost']:.1f} ± {b['stderr']:.1f} ({b['samples']}) | "
            f"{_pt(own)}: {own['mean_cost']:.1f} ± {own['stderr']:.1f} | {diff} | "
            f"{'yes' if b['significantly_better'] else 'no'} |"
        )
    return lines


def _pt(r: dict) -> str:
    return f"measure {tuple(r['times_measure'])}, update {tuple(r['times_update'])}"


def _readings(res: dict) -> list[str]:
    """Where our numbers and the paper's text part, and why."""
    parts = (_reading_delay, _reading_lookup, _reading_tmtu_ips, _reading_figs_7_8, _reading_peak)
    return ["", "## Reading the paper's numbers"] + [line for part in parts for line in ("", part(res))]


def _reading_delay(res: dict) -> str:
    """Section V-B1's "update as late as 19", against paired draws."""
    delay = res["checks"]["SMSU update delay"]
    base = delay["reference"]["mean_cost"]
    late = ", ".join(
        f"{p['times_update'][0]}: {100 * p['difference_to_reference'] / base:+.1f} % "
        f"(± {100 * p['difference_stderr'] / base:.1f})"
        for p in delay["points"][1:]
    )
    return (
        f'**"Update as late as 19 with < 1 % error" (Section V-B1).** Delaying SMSU\'s update from '
        f"{delay['reference']['times_update'][0]} costs, on {delay['samples']} paired draws: {late}. The paper read "
        "its < 1 % off a 1000-sample grid, where each mean has a standard error of about 4 %; paired draws resolve "
        "differences far smaller. Each step of delay fixes one more input to the nominal while the estimate is "
        "already known, and leaves one input fewer for the tail to correct with. The lookup table below "
        "still updates at 19, the paper's case, so that Fig. 11 can be compared with the paper's."
    )


def _reading_lookup(res: dict) -> str:
    """The lookup table's count, under both readings of the initial-angle std."""
    lt = res["lookup_table"]
    paper = int(lt["paper"].split()[0])
    return (
        f"**The lookup table's {lt['stored']} of {lt['of']} against the paper's {lt['paper']}.** How many "
        "sequences a table needs depends on how widely the measurement spreads. With the initial-angle standard "
        f"deviation that reproduces Table I ({lt['angle_std']:g} rad, docs/paper-readings.md) the measured angles need "
        f"{lt['stored']}; with the {lt['printed_angle_std']:g} rad the paper prints they need "
        f"{lt['stored_printed_angle_std']} (the paper: {paper}). "
        + (
            "So the paper appears to have built its table with the printed value and its Table I with the other."
            if abs(lt["stored_printed_angle_std"] - paper) <= 1
            else "Neither reading gives the paper's count."
        )
    )


def _reading_tmtu_ips(res: dict) -> str:
    """Where TMTU's integer programs went, against the paper's count."""
    tmtu = res["update_searches"]["TMTU-high"]
    first, final = tmtu["checks"][0], tmtu["checks"][-1]
    per_check = tmtu["searched"][0]["ip_solved"] if tmtu["searched"] else 0
    negligible = [x["updates"] for x in tmtu["searched"] if x["residual"] <= tmtu["threshold"]]
    outcome = (
        f"the first negligible one, {tuple(negligible[0])}, is taken"
        if negligible
        else "none negligible alone, so the update right after the earlier measurement is taken"
    )
    return (
        f"**TMTU's {res['table1']['TMTU-high']['ip_reduced']} integer programs against the paper's 2001.** We count "
        "every integer program Step 3 solves: the check of the single update at "
        f"{first['updates'][0]} (residual {first['residual']:.1f} against the threshold {tmtu['threshold']:.1f}), "
        f"Case 2's search for an earlier update, which tried {len(tmtu['searched'])} update times latest first "
        f"({', '.join(str(x['updates'][-1]) for x in tmtu['searched'])}; {per_check} programs each; {outcome}), "
        f"and the final check with updates at {tuple(final['updates'])}, plus one for the open loop: "
        f"{tmtu['ip_total'] + 1} in all. The paper's 2001 is the final check (1000 samples x 2 updates) and the "
        "open loop alone."
    )


def _reading_figs_7_8(res: dict) -> str:
    """The paper's text and captions disagree on Figs. 7 and 8."""
    return (
        '**Figs. 7 and 8.** The paper\'s text names them the other way round ("(15) is plotted in Fig. 8" for '
        'Q = 10, "in Fig. 7" for Q = 50); its captions put the higher disturbance in Fig. 8. We follow the '
        "captions: Fig. 7 is Q = 10 with its minimum at (16, 17), Fig. 8 is Q = 50 with its minimum at (18, 24)."
    )


def _reading_peak(res: dict) -> str:
    """Fig. 10's velocity peak, against those of the sequences as near-optimal as the paper's."""
    vp = res["velocity_peaks"]
    if vp["quartiles"][0] <= vp["paper"] <= vp["quartiles"][1]:
        where = "in the middle half"
    else:
        where = "inside that range" if vp["min"] <= vp["paper"] <= vp["max"] else "outside that range"
    return (
        f"**Fig. 10's velocity peak: {vp['ours']:.0f} rad/s against the paper's {vp['paper']:.0f}.** The peak "
        "belongs to the nominal sequence, not to the plant: many sequences reach the target almost exactly and "
        f"move differently on the way. Of all 2^N sequences, {vp['sequences']} end within the paper's nominal "
        f"error ({vp['max_error']:.2f}); their velocity peaks (at the sampling instants) range from "
        f"{vp['min']:.0f} to {vp['max']:.0f} rad/s, median {vp['median']:.0f}, quartiles "
        f"{vp['quartiles'][0]:.0f}-{vp['quartiles'][1]:.0f}. The paper's {vp['paper']:.0f} is {where}; ours, "
        f"the exact optimum of eq. (17), peaks at {vp['ours']:.0f}."
    )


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
        f"| case | measure | update | nominal bits | ours (fresh samples, {res['plant']} plant) | predicted | paper | "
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
        "open-loop optimum. 'Predicted' is J plus the expected residual at the update, from the planner's own "
        "independent draws (single update only): the closed-loop rows are planned with "
        '`objective = "closed-loop"`, what `onoff-cosim schedule --objective closed-loop` gives. '
        "The paper's bound for both rows is 1400.",
        "",
        f"No causal policy with two measurements can expect less than **{notes['floor']:.1f}** here (at "
        f"{tuple(notes['floor_times'])}): the expected cost is exactly J plus the expected tail residual, and the "
        "innovation of the last measurement leaves a residual no earlier input can remove (`closed_loop_floor`). "
        "Every set of times with a lower J bounds higher: it measures too late for the tail to absorb the last "
        "innovation.",
        "",
        f"Candidate sets of the closed-loop schedule ({notes['search']}; measure, update, expected cost): "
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
        f"6-bit sequences cover every Monte Carlo measurement (paper: {lt['paper']}; "
        f"{lt['stored_printed_angle_std']} with the printed initial-angle std, see above). "
        "`lut_16_19.json` and `lut_16_19.h` hold the table; `onoff-cosim run --lut lut_16_19.json` uses it.",
        "",
        "## Figures",
        "",
    ]
    return lines + [f"![{key}]({name})" for key, name in res["figures"].items()]


def write_report(out: Path, res: dict) -> Path:
    """Write ``out/report.md`` from the result of :func:`onoff_cosim.orchestrator.paper.reproduce.reproduce`."""
    lines = table1_markdown(res) + _bruteforce(res) + _readings(res) + _beyond(res)
    lines += _energy(res["energy"]) + _lookup_and_figures(res)
    return atomic_write(Path(out) / "report.md", "\n".join(lines) + "\n")
