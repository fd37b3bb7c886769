"""What the commands print without ``--json``: stdout for results, stderr for progress."""

from __future__ import annotations

import sys

import numpy as np

from ..jsonout import dumps
from ..notes import (
    format_energy,
    info,  # noqa: F401 (the commands print their progress through render.info)
)

__all__ = [
    "emit_json",
    "print_bruteforce",
    "print_campaign",
    "print_energy",
    "print_identification",
    "print_lut",
    "print_reproduce",
    "print_run",
    "print_schedule",
    "terminal_safe",
]

#: Characters a terminal acts on rather than shows, besides the C0 and C1 controls: the line
#: and paragraph separators and the bidirectional embeddings, overrides and isolates (which
#: reorder what is shown around them).
_INVISIBLE = frozenset("\u2028\u2029\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069")


def _escaped(ch: str) -> str:
    code = ord(ch)
    return f"\\x{code:02x}" if code <= 0xFF else f"\\u{code:04x}"


def terminal_safe(text: str, keep: str = "") -> str:
    """``text`` read from a file, safe to print on a terminal: each control character (C0, DEL,
    C1: an escape sequence that clears the screen or sets the title) and each character of
    ``_INVISIBLE`` shown as ``\\xNN`` or ``\\uNNNN``, except those in ``keep`` (say, newlines and
    tabs of a text's own layout). A backslash stays as it is."""

    def unsafe(ch: str) -> bool:
        code = ord(ch)
        return ch not in keep and (code < 0x20 or 0x7F <= code <= 0x9F or ch in _INVISIBLE)

    return "".join(_escaped(ch) if unsafe(ch) else ch for ch in text)


def emit_json(obj: dict) -> None:
    """Print exactly one JSON object on stdout (strict JSON: NaN and infinity as null)."""
    sys.stdout.write(dumps(obj) + "\n")
    sys.stdout.flush()


def print_schedule(scenario, p, out: dict) -> None:
    ol, m, u = out["open_loop"], out["measurements"], out["updates"]
    print(f"scenario          {scenario.name}  ({scenario.description})")
    print(f"horizon           N = {scenario.model.N} steps of {scenario.model.Ts:g} s")
    closed = out["objective"] == "closed-loop"
    if closed:  # the nominal sequence is chosen with the times, for the closed-loop cost (Step 2)
        print("Step 1  nominal sequence (chosen with the times for the closed-loop cost)")
    else:
        print("Step 1  open loop (eq. 17" + (", 23)" if p.open_loop.energy_weight else ")"))
    print(f"  sequence        {''.join(map(str, ol['sequence']))}")
    print(f"  nominal cost    {ol['nominal_cost']:.4g}")
    print(f"  expected cost   {_cost(ol['expected_cost'])}  (no measurement)")
    print(f"  switches        {ol['switches']} OFF-to-ON ({ol['transitions']} transitions)")
    print("Step 2  measurement times (eq. 18)")
    shifted = (
        f"  (searched best {tuple(m['searched_times'])}, moved {m['shifted_by']} earlier)" if m["shifted_by"] else ""
    )
    print(f"  times           {tuple(m['times'])}{shifted}")
    print(f"  reduced cost    {_cost(m['reduced_cost'])}")
    took = f"{m['search_s']:.2g} s"
    if closed:  # the nominal sequences of the candidate sets are chosen after the search
        took += f", and {ol['solve_s']:.2g} s choosing the candidates' nominal sequences"
    print(f"  search          {m['search_message']} ({took})")
    _print_updates(out, u, closed)
    d = out.get("interim")
    if d:
        first, last = d["inputs"]
        print(
            f"interim           inputs {first}-{last} chosen from the innovation at {d['measurement']}: "
            f"{len(d['choices'])} intervals (with them fixed: {_cost(d['single_update_cost'])})"
        )
    print(f"objective         {out['objective']}")
    print(
        f"predicted cost    {_cost(out['predicted_cost'])} +- {out['predicted_cost_stderr']:.2g}"
        + ("  (J + E[tail residual], exact up to quadrature)" if d else "  (J + E[tail residual])")
    )
    floor = out.get("closed_loop_floor")
    if floor:
        with_a = _count(len(floor["times"]), "measurement")
        print(
            f"  floor           {_cost(floor['value'])}: no causal policy with {with_a} "
            f"expects less ({floor_gap(floor)})"
            + ("" if floor["complete"] else " (a weaker bound: the search was cut)")
        )


def _print_updates(out: dict, u: dict, closed: bool) -> None:
    """``schedule``'s Step 3: the update times, what each aims at, the residual and the verdict."""
    print(f"Step 3  updates ({u['policy']} policy, delay {u['delay']})")
    print(f"  times           {tuple(u['times'])}")
    for a in u.get("aims", []):
        hedged = any(a["shift"])
        target = ", ".join(f"{v:.4g}" for v in a["target"])
        shift = ", ".join(f"{v:+.4g}" for v in a["shift"])
        print(f"  aims at {a['step']:<7} ({target})" + (f" = x_d + ({shift}), hedged" if hedged else " = x_d"))
    print(
        f"  tail residual   {out['tail_residual']:.3g} +- {out['tail_residual_stderr']:.2g}"
        f"  (negligible below {u['threshold']:.3g})"
    )
    verdict = u["message"]
    if closed and not u["assumption_holds"]:  # the paper's Step 3 remedy is what this objective does
        verdict = (
            f"assumption (12) fails: tail residual {out['tail_residual']:.4g} > {u['threshold']:.4g}; "
            "the closed-loop objective counts that residual in the predicted cost below"
        )
    print(f"  verdict         {verdict}")


def _count(n: int, noun: str) -> str:
    """``1 measurement``, ``2 measurements``."""
    return f"{n} {noun}" + ("" if n == 1 else "s")


def floor_gap(floor: dict) -> str:
    """The plan's gap to the closed-loop floor with its standard error, in percent."""
    return f"gap {100 * floor['gap']:.2f} % +- {100 * floor['gap_stderr']:.2g} %"


def print_run(scenario, result, reduced_cost: float, rrd, table) -> None:
    names = scenario.plant.map.state
    if result.final_state is not None:
        err = result.final_state - scenario.model.xd
        fs = ", ".join(f"{n} = {v:.5g}" for n, v in zip(names, result.final_state, strict=True))
        es = ", ".join(f"{n} {v:+.4g}" for n, v in zip(names, err, strict=True))
        print(f"final state       {fs}")
        print(f"final error       {es}")
        print(f"cost              {result.cost:.4g}  (||x(N) - xd||^2_W; reduced objective {_cost(reduced_cost)})")
    print(f"measurements      {tuple(result.measurement_times)}")
    proven = "" if result.tail_proven else "  (a tail was NOT proven optimal)"
    print(f"updates           {tuple(result.update_times)}{proven}")
    if result.interim is not None:
        print(f"interim           {result.interim_text()}")
    print(f"switches          {result.switches}")
    print(f"energy            sensor {format_energy(result.sensor_J)}, actuator {format_energy(result.actuator_J)}")
    if result.controller != "python":
        print(f"controller        the controller FMU {result.controller} (software in the loop)")
    if rrd is not None:
        print(f"recording         {rrd}  (open with: rerun {rrd})")
        print(f"time series       {table}")


def _cost(value: float) -> str:
    """A cost for the terminal, to six significant digits: a room's 0.0044 is not 0.00, a
    leg's 1439.1 keeps its decimal."""
    return format(value, ".6g")


def _num(value, spec: str) -> str:
    """A number for the terminal; ``n/a`` where there is none (one sample has no standard error)."""
    return "n/a" if value is None else format(value, spec)


def print_campaign(out: dict) -> None:
    where = f"{out['scenario']} on the {out['plant']} plant"
    print(f"scenario          {where}, {out['samples']} samples (seed {out['seed']})")
    closed_loop = f"{_num(out['mean_cost'], '.6g')} +- {_num(out['stderr'], '.3g')}"
    print(f"closed loop       {closed_loop}  (mean cost, standard error)")
    open_loop = f"{_num(out['open_loop_mean_cost'], '.6g')} +- {_num(out['open_loop_stderr'], '.3g')}"
    print(f"open loop         {open_loop}  (same draws)")
    print(f"reduced objective {_num(out['reduced_cost'], '.6g')}")
    print(f"tail residual     {_num(out['tail_residual_mean'], '.4g')}  (mean, at the final update)")
    print(f"integer programs  {out['ip_solved']}")
    resumed = out.get("wall_s_this_run") is not None and out["wall_s_this_run"] < out["wall_s"]
    this_run = f"  ({out['wall_s_this_run']:.1f} s in this run, resumed)" if resumed else ""
    print(f"wall time         {out['wall_s']:.1f} s{this_run}")
    print(f"results           {out['results']}")


def print_bruteforce(scenario, res, out: dict, samples: int) -> None:
    b = out["best"]
    print(f"{scenario.name}: {len(res.grid)} (measurement, update) combinations x {samples} samples")
    print(
        f"best              measure {tuple(b['times_measure'])}, update {tuple(b['times_update'])}: "
        f"{b['mean_cost']:.1f} +- {b['stderr']:.1f}"
    )
    print(f"integer programs  {res.ip_solved}  ({res.wall_s:.1f} s)")
    if "check" in out:
        c, own = out["check"], out["check"]["reference"]
        best = c["best"]
        verdict = "significantly better" if best["significantly_better"] else "not significantly better"
        print(f"on {c['samples']} fresh paired draws:")
        print(
            f"  best            measure {tuple(best['times_measure'])}, update {tuple(best['times_update'])}: "
            f"{best['mean_cost']:.1f} +- {best['stderr']:.1f}"
        )
        print(
            f"  the plan's      measure {tuple(own['times_measure'])}, update {tuple(own['times_update'])}: "
            f"{own['mean_cost']:.1f} +- {own['stderr']:.1f}"
        )
        print(
            f"  difference      {best['difference_to_reference']:+.1f} +- {best['difference_stderr']:.1f} "
            f"({verdict}, 2 paired standard errors)"
        )


def print_reproduce(res: dict, out: dict) -> None:
    print(f"report            {out['out']}")
    for row, r in res["table1"].items():
        print(f"{row:<12} reduced {r['reduced']:8.1f}   Monte Carlo {r['monte_carlo']:8.1f} +- {r['stderr']:.1f}")
    for row, b in res["beyond"].items():
        print(
            f"{row}: measure {tuple(b['times_measure'])}, update {tuple(b['times_update'])}: "
            f"{b['ours']:.1f} +- {b['stderr']:.1f} (paper {b['paper']})"
        )
    print(f"wall time {res['wall_s']:.1f} s (CPU {sum(res['stage_cpu_s'].values()):.1f} s):")
    for stage, seconds in res["stage_s"].items():
        print(f"  {seconds:8.1f} s  {stage}  (CPU {res['stage_cpu_s'][stage]:.1f} s)")


def print_lut(out: dict, cov, samples: int) -> None:
    print(
        f"{out['stored']} of {out['possible']} sequences cover the {samples} Monte Carlo measurements "
        f"({out['intervals']} intervals of the measured value)"
    )
    for k in (1, 2, 4, 8, 16):
        if k <= len(cov):
            print(f"  {k:>2} stored: optimal update available with probability {cov[k - 1]:.3f}")
    print(f"table             {out['json']}  (C header {out['header']})")


def print_plan_lut(out: dict) -> None:
    print(f"one table per update of the plan (measurements at {out['measurement_times']}):")
    for t in out["tables"]:
        print(
            f"  update at {t['update_step']:>3} (after the measurements at {t['measured_before']}): "
            f"{t['stored']} tails stored; the optimum is stored for {100 * t['coverage']:.1f} % of fresh draws"
        )
    print("  (where it is not, the stored tail of least predicted cost is applied)")
    print(f"table             {out['json']}  (C header {out['header']})")


def print_export(out: dict) -> None:
    plan = out["plan"]
    print(f"exported the controller of {out['scenario']} to {out['out']}/")
    times, updates = ([int(t) for t in plan[k].split()] for k in ("measurement_times", "update_times"))
    print(f"  measurements at {times}, updates at {updates}")
    for u in out["modes"]:
        print(f"  update at {u['step']:>3}: a tail of {u['inputs']} inputs, {u['mode']}")
    d = out.get("interim")
    if d:
        first, last = d["inputs"]
        print(f"  interim: inputs {first}-{last} from the innovation at {d['measurement']}, {d['intervals']} intervals")
    budget = out.get("node_budget", 0)
    solves = "unbounded" if not budget else f"of at most {budget} nodes"
    print(
        f"  {out.get('precision', 'double')} precision; tail solves {solves}; "
        f"measurements gated at {out.get('gate', 6.0):g} standard deviations"
    )
    print("  figures of this host's build (a target's own: the wcet report):")
    print(
        f"  RAM  {out['ram_bytes']:>7} B   sizeof(onoff_controller) here, all of the controller's state; "
        f"{out.get('ram_bytes_32bit', 0)} B laid out for a 32-bit ABI (AAPCS)"
    )
    print(f"  ROM  {out['rom_bytes']:>7} B   code and constant data of the host objects (`size`: text + data):")
    for name, o in out["objects"].items():
        print(f"         {o['text'] + o['data']:>7} B   {name}")
    print(f"  compiled with {' '.join(out['flags'])}")
    for version, fmu in sorted(out["fmus"].items(), reverse=True):
        print(f"  controller FMU ({version[3:]}.0 co-simulation): {out['out']}/{fmu}")
    if out.get("target"):
        print_target(out["target"])
    print(f"  files: {', '.join(out['files'])}")


def print_target(t: dict) -> None:
    """The export's figures on its ``--target`` (:func:`onoff_cosim.orchestrator.export.target.measure_target`)."""
    low, bound = t["cycles_per_instruction"]
    mhz = t["clock_hz"] / 1e6
    print(f"  on {t['description']} at {mhz:g} MHz, by emulation:")
    print(
        f"    worst case of {t['emulated_runs']} of {t['host_seeds']} runs on the design model emulated (those whose "
        f"tail search visits most nodes first); time at {low:g}-{bound:g} cycles an instruction, {bound:g} the bound"
    )
    if not t["complete"]:
        print("    (emulation stopped at 10 times a deadline: the figures marked >= are lower bounds)")
    print("    step           instructions  soft float       time (us)   deadline  fits")
    rows = [("update", s) for s in t["updates"]] + ([("other", t["plain"])] if t["plain"] else [])
    for what, s in rows:
        label = "interim" if s["step"] == t.get("interim_step") else what
        n = f"{'>=' if not s['complete'] else ''}{s['instructions']:,}"
        print(
            f"    {label:<7} {s['step']:>3}   {n:>14}  {100 * s['soft_float_share']:8.0f} %  "
            f"{s['us_low']:7.0f}-{s['wcet_us']:<7.0f}  {s['deadline_us']:6.0f} us  {'yes' if s['fits'] else 'NO'}"
        )
    if t.get("plain_range"):
        lo, hi = t["plain_range"]
        print(f"    the other steps, the worst of each: {lo:,}-{hi:,} instructions")
    print(f"    stack {t['stack_bytes']} B (deepest call), RAM {t['ram_bytes']} B (sizeof(onoff_controller) there)")
    print(f"    ROM {t['rom_bytes']} B (code and constants that link, {t['rom_library_bytes']} B of it compiler-rt)")
    search = t.get("node_budget_search")
    if search:
        print_budget_search(search)
    if not t["fits"]:
        print(f"    OVERRUN at step(s) {t['overruns']}: kept by --allow-overrun")


def print_budget_search(b: dict) -> None:
    """How ``--node-budget auto`` set the budget from the deadline (issue 32)."""
    for k, f in b["fits"].items():
        if f.get("per_node") is None:
            print(f"    update {k}: no cost per node measured ({f['points']} runs finished)")
            continue
        ls = f.get("least_squares")
        fitted = f" (least squares: {ls[0]:,.0f} + {ls[1]:,.1f}/node)" if ls else ""
        print(
            f"    update {k}: {f['fixed']:,.0f} + {f['per_node']:,.1f} instructions a node, the line above all "
            f"{f['points']} runs emulated at {f['nodes'][0]:,}-{f['nodes'][1]:,} nodes{fitted}"
        )
    if "reason" in b:
        print(f"    no node budget fits: {b['reason']} (tried {b.get('tried', [])})")
        return
    print(
        f"    node budget {b['budget']:,} (set from the deadline; tried {b['tried']}): {b['budget_hit_runs']} of "
        f"{b['host_runs']} runs on this machine hit it, mean tail gap {b['mean_tail_gap']:.4g}; mean cost "
        f"{b['mean_cost']:.6g} against {b['mean_cost_unbounded']:.6g} unbounded ({100 * b['cost_change']:+.3f} %)"
    )
    for s in b["unbounded_updates"]:
        print(f"    unbounded, update {s['step']} took {s['instructions']:,} instructions ({s['wcet_us']:,.0f} us)")


def print_energy(res: dict) -> None:
    rows = res["open_loop_energy"]
    objective = rows[0]["objective"] if rows else ""
    how = "1/2 C V^2 per switch-on" if res.get("actuation", "capacitive") == "capacitive" else "power while ON"
    print(f"actuator energy counted as {how} ({format_energy(res.get('actuator_unit_J', 0.0))} each)")
    print(f"energy-aware open loop (eq. 23), one measurement, times for the {objective} objective:")
    print("  weight    switches  actuator   nominal    mean cost        closed-loop switches, actuator")
    for r in rows:
        print(
            f"  {r['energy_weight']:8.0e}  {r['open_loop_switches']:>8}  "
            f"{format_energy(r['open_loop_actuator_J']):>9}  "
            f"{r['nominal_cost']:8.3g}  {r['mean_cost']:8.4g} +- {r['stderr']:<7.3g}  {r['mean_switches']:6.2f}, "
            f"{format_energy(r['mean_actuator_J'])}"
        )
    print("energy of a motion against error:")
    print("  a  sensor      actuator    total       mean cost")
    for r in res["sensing_energy"]:
        mark = "  (Pareto)" if r["pareto_optimal"] else ""
        mark += "  (the --plan file's plan)" if r.get("plan_file") else ""
        energies = "  ".join(f"{format_energy(r[k]):<10}" for k in ("sensor_J", "actuator_J", "total_J"))
        print(f"  {r['measurements']}  {energies}  {r['mean_cost']:8.4g} +- {r['stderr']:.3g}{mark}")


def model_toml(result, out: dict, name: str, plant_map) -> str:
    """A ``[model]`` table of an identification, to paste into a scenario: Ts, A, B, the offset
    where there is one, and C: the rows picking the measured outputs among the states where they
    are states, else the C and the output offset (``output_offset``, y = C x + d_y) fitted from
    the samples, the output's fit in a comment; the fit in a comment above."""
    states = list(plant_map.state)
    lines = [
        f"# identified from {name} at Ts = {result.Ts:g} s: {result.samples} samples, states {', '.join(states)},",
        f"# fit error {result.fit_error:.3g} (relative), condition number {result.condition:.3g}",
        "[model]",
        f"Ts = {result.Ts!r}",
        f"A = {_toml_matrix(result.A)}",
        f"B = {_toml_vector(result.B[:, 0])}",
    ]
    if result.offset.any():
        lines.append(f"offset = {_toml_vector(result.offset)}")
    if result.Bw is None:
        lines.append("# Bw: no disturbance input is mapped, so how the disturbance enters was not identified")
    elif not np.allclose(result.Bw, result.B, rtol=1e-6, atol=1e-12 * float(np.abs(result.B).max())):
        lines.append(f"Bw = {_toml_vector(result.Bw[:, 0])}  # the disturbance input enters otherwise than B")
    measured = ", ".join(plant_map.measured)
    if not all(m in states for m in plant_map.measured):
        fit = f"relative error {result.output_fit_error:.3g}"
        lines.insert(2, f"# C fitted: {measured} = C x + output_offset over the samples, {fit}")
    lines.append(f"C = {_toml_matrix(result.C)}")
    if result.output_offset is not None and result.output_offset.any():
        lines.append(f"output_offset = {_toml_vector(result.output_offset)}")
    return "\n".join(lines)


def _toml_vector(values) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def _toml_matrix(rows) -> str:
    return "[" + ", ".join(_toml_vector(r) for r in rows) + "]"


def print_identification(result, out: dict, name: str) -> None:
    import numpy as np

    print(
        f"identified from {name} at Ts = {result.Ts:g} s ({result.samples} samples, states {', '.join(out['state'])})"
    )
    print("A =\n" + np.array2string(result.A, precision=6))
    print("B =\n" + np.array2string(result.B, precision=6))
    print(f"offset = {np.array2string(result.offset, precision=6)}  (about {np.array2string(result.around)})")
    if result.C is not None:
        print("C =\n" + np.array2string(result.C, precision=6))
        if result.output_offset is not None and result.output_offset.any():
            print(f"output_offset = {np.array2string(result.output_offset, precision=6)}")
    print(f"condition number of the regressors = {result.condition:.3g}")
    print(f"fit error (relative) = {result.fit_error:.3g}")
