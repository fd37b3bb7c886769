"""``onoff-cosim reproduce``: Table I, Figures 3-11 and the studies beyond the paper, in one report."""

from __future__ import annotations

import resource
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from onoff_cosim.controller.closed_loop import choose_nominal_sequence
from onoff_cosim.controller.lut import build_lookup_table
from onoff_cosim.controller.objective import reduced_objective
from onoff_cosim.controller.openloop import near_optimal_peaks, nominal_trajectory
from onoff_cosim.controller.planning import PlanningSettings, Sensing, plan
from onoff_cosim.controller.stats import mean_stderr
from onoff_cosim.controller.updates import all_updates
from onoff_cosim.plant_fmu import atomic_write

from ..campaign.runner import close_worker, run_campaign
from ..campaign.studies import bruteforce, confirm_best, energy_tradeoff, paired_check
from ..config.lutfile import write_lookup_table
from ..config.plans import PlanChange, scenario_plan
from ..config.scenario import load_scenario
from ..errors import UserError
from ..jsonout import dumps
from ..record.report import write_report_recording
from .figures import close_figure, energy_figure, lookup_table_figure, save_figure, section_v_figures
from .report import PAPER_TABLE_I, table1_markdown, write_report

__all__ = ["PAPER_TABLE_I", "ROWS", "reproduce"]

#: The scenario of each row of Table I.
ROWS = {
    "open-loop": "paper-smsu",
    "SMSU": "paper-smsu",
    "TMSU": "paper-tmsu",
    "TMSU-high": "paper-tmsu-high",
    "TMTU-high": "paper-tmtu-high",
}
_MEASURED_ROWS = ("SMSU", "TMSU", "TMSU-high", "TMTU-high")


def _campaigns(mc_dir: Path, *, samples, seed, plant, workers, progress, log) -> dict:
    """Table I's Monte Carlo column: one resumable campaign per row."""
    campaigns = {}
    for row in _MEASURED_ROWS:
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
    close_worker()  # their FMU processes end with the stage, so that their CPU time counts in it
    return campaigns


def _bruteforce(scen: dict, plans: dict, *, samples: int, seed: int) -> dict:
    """The complete enumeration each row is compared against (design model)."""
    rows = {"SMSU": (1, False), "TMSU": (2, False), "TMSU-high": (2, False), "TMTU-high": (2, True)}
    return {
        row: bruteforce(
            scen[row].model, a, samples=samples, seed=seed, multiple=multiple, bits=plans[row].open_loop.bits
        )
        for row, (a, multiple) in rows.items()
    }


def _checks(scen: dict, plans: dict, bf: dict, *, samples: int, seed: int) -> dict:
    """Each row's best grid points and its own point again on fresh paired draws, and for
    SMSU the cost of delaying its update (the paper: "as late as 19 with < 1 % error")."""
    out = {}
    for row, p in plans.items():
        if row in bf:
            own = (p.measurement_times, p.updates.times)
            out[row] = confirm_best(bf[row], scen[row].model, p.open_loop.bits, own, samples=samples, seed=(seed, 1))
    smsu = plans["SMSU"]
    (Tl,) = smsu.measurement_times
    delays = [((Tl,), (Tu,)) for Tu in range(Tl, min(Tl + 5, smsu.open_loop.bits.size))]
    out["SMSU update delay"] = paired_check(
        scen["SMSU"].model, smsu.open_loop.bits, delays, delays[0], samples=samples, seed=(seed, 1)
    )
    return out


def _paired_rows(campaigns: dict) -> dict:
    """Differences between rows sample by sample: every row draws sample i from the same seed."""
    out = {}
    for row, base in (("TMSU", "SMSU"), ("TMTU-high", "TMSU-high")):
        d = np.asarray(campaigns[row].rows["cost"]) - np.asarray(campaigns[base].rows["cost"])
        mean, stderr = mean_stderr(d)
        out[row] = {"minus": base, "mean": mean, "stderr": stderr}
    return out


def _table1(scen: dict, plans: dict, campaigns: dict, bf: dict, checks: dict) -> dict:
    """Our Table I: reduced objective, Monte Carlo mean and integer programs per row."""
    c = campaigns["SMSU"].summary()
    table = {
        "open-loop": {
            "reduced": reduced_objective(scen["SMSU"].model, ()) + plans["SMSU"].open_loop.nominal_cost,
            "monte_carlo": c["open_loop_mean_cost"],
            "stderr": c["open_loop_stderr"],
            "ip_bruteforce": 1,
            "ip_reduced": 1,
            "times_measure": [],
            "times_update": [],
        }
    }
    for row in _MEASURED_ROWS:
        s, p = campaigns[row].summary(), plans[row]
        table[row] = {
            "reduced": p.reduced_cost,
            "monte_carlo": s["mean_cost"],
            "stderr": s["stderr"],
            "ip_bruteforce": bf[row].ip_solved,
            "ip_reduced": p.updates.ip_solved + 1,
            "times_measure": list(p.measurement_times),
            "times_update": list(p.updates.times),
            "bruteforce_best": {
                **checks[row].to_json()["best"],
                "samples": checks[row].samples,
                "seed": checks[row].seed,
                "grid_best": bf[row].to_json()["best"],
                "grid_samples": bf[row].samples,
            },
        }
    for row, d in _paired_rows(campaigns).items():
        table[row]["paired_difference"] = d
    return table


def _variants(high_plan, high, seed: int):
    """The high-disturbance rows again with the nominal sequence (and the times) chosen for the closed loop:
    with the paper's times, and as ``plan()` with `objective = "closed-loop"`` plans them (what ``schedule
    --objective closed-loop`` gives), with one update and with an update after every measurement."""
    chosen = choose_nominal_sequence(high, high_plan.measurement_times, high_plan.updates.times[-1], seed=seed)
    closed = plan(high, Sensing(2, update_policy="single"), PlanningSettings(objective="closed-loop"), seed=seed)
    every = all_updates(high, closed.open_loop.bits, closed.measurement_times, seed=seed)
    bits, times = closed.open_loop.bits, closed.measurement_times
    variants = {
        "TMSU-high": (ROWS["TMSU-high"], PlanChange(bits=chosen["bits"]), chosen["expected_cost"], "paper's times"),
        "TMTU-high": (ROWS["TMTU-high"], PlanChange(bits=chosen["bits"]), None, "paper's times"),
        "TMSU-high, times for the closed loop": (
            ROWS["TMSU-high"],
            PlanChange(bits=bits, times=times, updates=closed.updates.times),
            closed.predicted_cost,
            "chosen times",
        ),
        "TMTU-high, times for the closed loop": (
            ROWS["TMTU-high"],
            PlanChange(bits=bits, times=times, updates=every.times),
            None,
            "chosen times",
        ),
    }
    notes = {
        "residual_paper_times": chosen["criterion"],
        "residual_default_nominal": chosen["criterion_default"],
        "schedule_candidates": [[list(t), u, c] for t, u, c in closed.candidates],
        "search": closed.schedule.message,
        "floor": closed.floor.value,
        "floor_times": list(closed.floor.times),
    }
    return variants, notes


def _beyond(mc_dir: Path, plans: dict, variants: dict, *, fresh_samples, seed, plant, workers, progress) -> dict:
    """Each variant validated on fresh samples of the plant, against the paper's row."""
    beyond = {}
    for name, (ref, change, predicted, kind) in variants.items():
        override = change.to_json()
        slug = name.replace(", ", "-").replace(" ", "_")
        s = run_campaign(
            ref,
            samples=fresh_samples,
            seed=seed + 1000,
            plant=plant,
            workers=workers,
            out_dir=mc_dir / f"{slug}-{plant}-{seed + 1000}-{fresh_samples}",
            resume=True,
            progress=progress,
            change=change,
            open_loop=False,
        ).summary()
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
    close_worker()
    return beyond


def beyond_rows(beyond: dict) -> list[dict]:
    """``beyond.json``: one row per case of the beyond-the-paper table, with what made it."""
    return [
        {
            "case": name,
            "objective": "closed-loop" if b["kind"] == "chosen times" else "paper times, nominal for the closed loop",
            "times_measure": b["times_measure"],
            "times_update": b["times_update"],
            "nominal_bits": "".join(str(int(v)) for v in b["nominal_sequence"]),
            "samples": b["samples"],
            "seed": b["seed"],
            "mean": b["ours"],
            "stderr": b["stderr"],
            "predicted": b["predicted"],
            "paper": b["paper"],
        }
        for name, b in beyond.items()
    ]


#: The initial-angle standard deviation the paper prints (docs/paper-readings.md: 0.01 reproduces Table I).
PRINTED_ANGLE_STD = 0.1


def _lookup_tables(model, bits, *, samples: int, seed: int):
    """Section V-B4's table (measure at 16, update at 19), and how many sequences it would
    need with the initial-angle std the paper prints; (the table, the counts)."""
    lut = build_lookup_table(model, bits, 16, 19, samples=samples, seed=seed)
    printed = replace(model, P0=np.diag([PRINTED_ANGLE_STD**2, *np.diag(model.P0)[1:]]))
    lut_printed = build_lookup_table(printed, bits, 16, 19, samples=samples, seed=seed)
    return lut, {
        "stored": int(len(lut.sequences)),
        "of": int(2**lut.n_bits),
        "paper": "31 of 64",
        "stored_printed_angle_std": int(len(lut_printed.sequences)),
        "printed_angle_std": PRINTED_ANGLE_STD,
        "angle_std": float(np.sqrt(model.P0[0, 0])),
        "measure_step": 16,
        "update_step": 19,
    }


def _velocity_peaks(model, smsu_plan, reduced_open_loop: float) -> dict:
    """Fig. 10's velocity peak: ours, and its spread over the sequences as near-optimal as the paper's.

    The paper's open-loop reduced value (695.4) less ours without the nominal error
    (trace(W P_N)) is the nominal error its sequence had; every sequence at most that far
    from the target is enumerated.
    """
    nominal_error = PAPER_TABLE_I["open-loop"][0] - (reduced_open_loop - smsu_plan.open_loop.nominal_cost)
    census = near_optimal_peaks(model, nominal_error, state=1)
    ours = float(np.abs(nominal_trajectory(model, smsu_plan.open_loop.bits)[:, 1]).max())
    return {**census, "ours": ours, "paper": 126.0}


def _update_search(p) -> dict:
    """Where Step 3's integer programs went: each check of the final residual, and Case 2's tries."""
    u = p.updates
    return {
        "checks": [{"updates": list(ups), "residual": float(m)} for ups, m in u.history],
        "searched": [{"updates": list(ups), "residual": float(m), "ip_solved": int(n)} for ups, m, n in u.searched],
        "ip_search": int(sum(n for _, _, n in u.searched)),
        "ip_total": int(u.ip_solved),
        "threshold": float(u.threshold),
    }


def cpu_seconds() -> float:
    """CPU seconds (user and system) of this process and of its children that have ended."""
    own, ended = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + ended.ru_utime + ended.ru_stime


class Stages:
    """The wall time of each stage of a long command, stage after stage with no gap between
    them (so they sum to the total), each said through ``log`` as it ends; and each stage's
    CPU seconds (``cpu_seconds``: this process and the processes that ended in the stage,
    which other work on a shared machine moves far less than the wall time)."""

    def __init__(self, log):
        self.log, self.seconds, self.cpu = log, {}, {}
        self.started = self._mark = time.perf_counter()
        self._cpu_mark = cpu_seconds()

    def done(self, name: str) -> None:
        now, cpu = time.perf_counter(), cpu_seconds()
        self.seconds[name], self.cpu[name] = now - self._mark, cpu - self._cpu_mark
        self._mark, self._cpu_mark = now, cpu
        self.log(f"  ({name}: {self.seconds[name]:.1f} s, CPU {self.cpu[name]:.1f} s)")

    @property
    def total(self) -> float:
        return self._mark - self.started


def _make_out(out_dir) -> Path:
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot create the folder ({exc.strerror or exc})") from None
    return out


def _figures_and_studies(out: Path, scen, plans, bf, table, seed: int, grid_samples: int, log, stages: Stages):
    """Figs. 3-11, the energy study, the lookup tables and the velocity census, figures saved."""
    log("figures ...")
    drawn = section_v_figures(scen, plans, bf, load_scenario("paper-full-state").model, seed, grid_samples)
    figs = {key: save_figure(fig, out / f"{key}.png", close=False) for key, fig in drawn.items()}
    stages.done("figures 3-10")
    log("energy trade-off and lookup tables ...")
    smsu = scen["SMSU"]
    sensor_J = smsu.sensing.energy_per_sample
    energy = energy_tradeoff(smsu.model, samples=max(1000, grid_samples), seed=seed, sensor_J=sensor_J)
    figs["pareto"] = save_figure(energy_figure(energy), out / "pareto.png")
    lut, lookup = _lookup_tables(smsu.model, plans["SMSU"].open_loop.bits, samples=grid_samples, seed=seed)
    figs["fig11"] = save_figure(lookup_table_figure(lut), out / "fig11.png")
    write_lookup_table(lut, out / "lut_16_19.json")
    stages.done("energy trade-off and lookup tables")
    log("the velocity peaks of the near-optimal nominal sequences (Fig. 10) ...")
    peaks = _velocity_peaks(smsu.model, plans["SMSU"], table["open-loop"]["reduced"])
    stages.done("velocity peaks")
    return drawn, figs, energy, lookup, peaks


def reproduce(
    out_dir: str | Path,
    *,
    samples: int = 10000,
    seed: int = 0,
    workers: int = 1,
    plant: str = "fmu",
    fresh_samples: int = 16000,
    grid_samples: int = 1000,
    check_samples: int = 40000,
    progress: bool = True,
    log=print,
) -> dict:
    """Reproduce Table I and Figures 3-11, and go past the paper where it stopped.

    ``samples``: Table I's Monte Carlo column, a campaign per row on ``plant``, every row
    drawing sample i from the same seed (paired). ``grid_samples``: the brute-force grids
    (Fig. 6), the figures' Monte Carlo and the lookup table (the paper's 1000).
    ``check_samples``: fresh paired draws re-running each grid's best points and the row's
    own point. ``fresh_samples``: fresh plant samples for the rows beyond the paper. The
    result's ``stage_s``: each stage's wall time (summing to ``wall_s``); ``stage_cpu_s`` its CPU time.
    """
    out = _make_out(out_dir)
    stages = Stages(log)
    mc_dir = out / "campaigns"
    scen = {k: load_scenario(v) for k, v in ROWS.items()}
    plans = {k: scenario_plan(s) for k, s in scen.items()}
    stages.done("plans")
    run = dict(seed=seed, plant=plant, workers=workers, progress=progress)
    campaigns = _campaigns(mc_dir, samples=samples, log=log, **run)
    stages.done(f"Table I campaigns ({plant} plant)")
    log("brute force over measurement and update times (design model) ...")
    bf = _bruteforce(scen, plans, samples=grid_samples, seed=seed)
    stages.done("brute force grids")
    log(f"the grids' best points again on {check_samples} fresh paired draws ...")
    checks = _checks(scen, plans, bf, samples=check_samples, seed=seed)
    table = _table1(scen, plans, campaigns, bf, checks)
    stages.done("checks of the grids' best points")
    log(f"choosing nominal sequences for the high-disturbance cases; validating on {fresh_samples} fresh samples ...")
    variants, beyond_notes = _variants(plans["TMSU-high"], scen["TMSU-high"].model, seed)
    stages.done("nominal sequences and times for the closed loop")
    beyond = _beyond(mc_dir, plans, variants, fresh_samples=fresh_samples, **run)
    stages.done(f"campaigns beyond the paper ({plant} plant)")
    studies = _figures_and_studies(out, scen, plans, bf, table, seed, grid_samples, log, stages)
    drawn, figs, energy, lookup, peaks = studies
    result = {
        "table1": table,
        "beyond": beyond,
        "beyond_notes": beyond_notes,
        "energy": energy,
        "figures": figs,
        "lookup_table": lookup,
        "checks": {row: c.to_json() for row, c in checks.items()},
        "velocity_peaks": peaks,
        "update_searches": {row: _update_search(plans[row]) for row in _MEASURED_ROWS},
        **{"samples": samples, "seed": seed, "plant": plant},
        **{"stage_s": stages.seconds, "stage_cpu_s": stages.cpu, "wall_s": stages.total},
    }
    _write(out, result, drawn, stages)
    return result


def _write(out: Path, result: dict, drawn: dict, stages: Stages) -> None:
    """Table I, the rows beyond the paper, the report (with the stages so far: its own writing
    is not in it) and its recording; then ``result`` gets the last stage and the total."""
    atomic_write(out / "table1.json", dumps(result["table1"], indent=2))
    atomic_write(out / "beyond.json", dumps(beyond_rows(result["beyond"]), indent=2))
    write_report(out, result)
    write_report_recording(out / "report.rrd", drawn, "\n".join(table1_markdown(result)))
    for fig in drawn.values():
        close_figure(fig)
    stages.done("report, tables and recording written")
    result["stage_s"], result["stage_cpu_s"], result["wall_s"] = dict(stages.seconds), dict(stages.cpu), stages.total
