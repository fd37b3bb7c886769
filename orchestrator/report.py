"""``onoff-cosim reproduce``: Table I, Figures 3-11 and the studies beyond the paper, in one report."""

from __future__ import annotations

import time
from pathlib import Path

from onoff_cosim.controller.beyond import choose_nominal_sequence, closed_loop_schedule
from onoff_cosim.controller.lut import build_lookup_table
from onoff_cosim.controller.objective import reduced_objective
from onoff_cosim.plant_fmu import atomic_write

from .errors import UserError
from .figures import close_figure, energy_figure, lookup_table_figure, save_figure, section_v_figures
from .jsonout import dumps
from .lutfile import write_lookup_table
from .markdown import PAPER_TABLE_I, table1_markdown, write_report
from .montecarlo import run_campaign, scenario_plan
from .report_recording import write_report_recording
from .scenario import load_scenario
from .studies import bruteforce, energy_tradeoff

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
    return campaigns


def _bruteforce(scen: dict, *, samples: int, seed: int) -> dict:
    """The complete enumeration each row is compared against (design model)."""
    high = scen["TMSU-high"].model
    return {
        "SMSU": bruteforce(scen["SMSU"].model, 1, samples=samples, seed=seed),
        "TMSU": bruteforce(scen["TMSU"].model, 2, samples=samples, seed=seed),
        "TMSU-high": bruteforce(high, 2, samples=samples, seed=seed),
        "TMTU-high": bruteforce(high, 2, samples=samples, seed=seed, multiple=True),
    }


def _table1(scen: dict, plans: dict, campaigns: dict, bf: dict) -> dict:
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
            "bruteforce_best": bf[row].to_json()["best"],
        }
    return table


def _variants(high_plan, high, seed: int):
    """The high-disturbance rows again with the nominal sequence (and the times) chosen for the closed loop."""
    chosen = choose_nominal_sequence(high, high_plan.measurement_times, high_plan.updates.times[-1], seed=seed)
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
    notes = {
        "residual_paper_times": chosen["criterion"],
        "residual_default_nominal": chosen["criterion_default"],
        "schedule_candidates": [[list(t), u, c] for t, u, c in sched.candidates],
    }
    return variants, notes


def _beyond(mc_dir: Path, plans: dict, variants: dict, *, fresh_samples, seed, plant, workers, progress) -> dict:
    """Each variant validated on fresh samples of the plant, against the paper's row."""
    beyond = {}
    for name, (ref, override, predicted, kind) in variants.items():
        override = {k: [int(v) for v in vals] for k, vals in override.items()}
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
            plan_override=override,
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


def _make_out(out_dir) -> Path:
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot create the folder ({exc.strerror or exc})") from None
    return out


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
    out = _make_out(out_dir)
    t_start = time.perf_counter()
    mc_dir = out / "campaigns"
    scen = {k: load_scenario(v) for k, v in ROWS.items()}
    plans = {k: scenario_plan(s) for k, s in scen.items()}
    run = dict(seed=seed, plant=plant, workers=workers, progress=progress)
    campaigns = _campaigns(mc_dir, samples=samples, log=log, **run)
    log("brute force over measurement and update times (design model) ...")
    bf = _bruteforce(scen, samples=samples, seed=seed)
    table = _table1(scen, plans, campaigns, bf)
    log(f"choosing nominal sequences for the high-disturbance cases; validating on {fresh_samples} fresh samples ...")
    variants, beyond_notes = _variants(plans["TMSU-high"], scen["TMSU-high"].model, seed)
    beyond = _beyond(mc_dir, plans, variants, fresh_samples=fresh_samples, **run)
    log("figures ...")
    full = load_scenario("paper-full-state").model
    drawn = section_v_figures(scen, plans, bf, full, seed, samples)
    figs = {key: save_figure(fig, out / f"{key}.png", close=False) for key, fig in drawn.items()}
    log("energy trade-off and lookup table ...")
    smsu = scen["SMSU"]
    energy = energy_tradeoff(smsu.model, samples=max(1000, samples), seed=seed, sensor_J=smsu.sensor_energy_J)
    figs["pareto"] = save_figure(energy_figure(energy), out / "pareto.png")
    lut = build_lookup_table(smsu.model, plans["SMSU"].open_loop.bits, 16, 19, samples=samples, seed=seed)
    figs["fig11"] = save_figure(lookup_table_figure(lut), out / "fig11.png")
    write_lookup_table(lut, out / "lut_16_19.json")
    lookup = {"stored": int(len(lut.sequences)), "of": int(2**lut.n_bits), "paper": "31 of 64"}
    result = {
        "table1": table,
        "beyond": beyond,
        "beyond_notes": beyond_notes,
        "energy": energy,
        "figures": figs,
        "lookup_table": {**lookup, "measure_step": 16, "update_step": 19},
        "samples": samples,
        "seed": seed,
        "plant": plant,
        "wall_s": time.perf_counter() - t_start,
    }
    atomic_write(out / "table1.json", dumps(table, indent=2))
    atomic_write(out / "beyond.json", dumps(beyond_rows(beyond), indent=2))
    write_report(out, result)
    write_report_recording(out / "report.rrd", drawn, "\n".join(table1_markdown(result)))
    for fig in drawn.values():
        close_figure(fig)
    return result
