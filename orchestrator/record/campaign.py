"""The recording of a Monte Carlo campaign: where the final states land, the costs, the running mean."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from onoff_cosim.plant_fmu import atomic_path

from ..campaign.runner import Campaign, sample_seed
from ..config.plans import open_loop_plan_of, scenario_plan
from ..config.scenario import Scenario
from ..jsonout import dumps
from .blueprints import COLORS, campaign_blueprint
from .run import RecordingFile, end_recording, package_versions

__all__ = ["TRAJECTORIES", "record_campaign", "write_campaign_recording"]

#: How many samples' trajectories the recording overlays.
TRAJECTORIES = 50


def _ellipse(W2: np.ndarray, cost: float, center, scale: float, count: int = 120) -> np.ndarray:
    """Points of {x : (x - center)' W2 (x - center) = cost} in plotted coordinates (first axis x scale)."""
    vals, vecs = np.linalg.eigh(W2)
    t = np.linspace(0.0, 2 * np.pi, count)
    circle = np.stack([np.cos(t), np.sin(t)], axis=1) * np.sqrt(cost / vals)
    pts = circle @ vecs.T + center
    return pts * [scale, 1.0]


def _log_plane(rec, rr, scenario: Scenario, camp: Campaign, scale: float) -> None:
    """Final states in the plane of the first two states, the target and the mean-cost ellipse."""
    model = scenario.model
    for key, column, color in (
        ("closed_loop", "final_state", "closed_loop"),
        ("open_loop", "open_loop_final_state", "open_loop"),
    ):
        xs = np.asarray(camp.rows[column], dtype=float)[:, :2]
        xs = xs[np.all(np.isfinite(xs), axis=1)]
        if len(xs):
            rec.log(
                f"final_state/{key}", rr.Points2D(xs * [scale, 1.0], colors=[COLORS[color]], radii=0.6), static=True
            )
    target = model.xd[:2] * [scale, 1.0]
    rec.log(
        "final_state/target",
        rr.Points2D([target], colors=[COLORS["target"]], radii=1.5),
        static=True,
    )
    mean_cost = float(np.mean(camp.rows["cost"]))
    ring = _ellipse(model.W[:2, :2], mean_cost, model.xd[:2], scale)
    rec.log(
        "final_state/mean_cost_ellipse",
        rr.LineStrips2D([ring], colors=[COLORS["closed_loop"]]),
        static=True,
    )


def _log_costs(rec, rr, camp: Campaign) -> np.ndarray:
    """Cost histograms (closed and open loop on the same bins) and the running mean with its band."""
    closed = np.asarray(camp.rows["cost"], dtype=float)
    opened = np.asarray(camp.rows["open_loop_cost"], dtype=float)
    both = np.concatenate([closed, opened[np.isfinite(opened)]])
    edges = np.linspace(0.0, float(np.percentile(both, 99)) if len(both) else 1.0, 41)
    for key, values in (("closed_loop", closed), ("open_loop", opened[np.isfinite(opened)])):
        if len(values):
            counts, _ = np.histogram(np.clip(values, 0, edges[-1]), bins=edges)
            width = np.diff(edges)  # the x axis in cost units: each bar at its bin's centre
            chart = rr.BarChart(counts, color=COLORS[key], abscissa=edges[:-1] + 0.5 * width, widths=width)
            rec.log(f"cost/histogram/{key}", chart, static=True)
    n = np.arange(1, len(closed) + 1)
    for key, values in (("closed_loop", closed), ("open_loop", opened)):
        if not np.all(np.isfinite(values)):
            continue
        mean = np.cumsum(values) / n
        var = np.maximum(np.cumsum(values**2) / n - mean**2, 0.0) * n / np.maximum(n - 1, 1)
        se = np.sqrt(var / n)
        for part, series in (("mean", mean), ("upper", mean + 2 * se), ("lower", mean - 2 * se)):
            entity = f"cost/running_mean/{key}/{part}"
            name = f"{key.replace('_', ' ')}" + ("" if part == "mean" else f" {'+' if part == 'upper' else '−'}2 se")
            rec.log(
                entity,
                rr.SeriesLines(names=name, colors=[COLORS[key]], widths=2.0 if part == "mean" else 0.7),
                static=True,
            )
            rec.send_columns(
                entity, indexes=[rr.TimeColumn("sample", sequence=n)], columns=rr.Scalars.columns(scalars=series)
            )
    return edges


def _log_trajectories(rec, rr, scenario: Scenario, camp: Campaign, plant: str) -> None:
    """The first samples again (the same seeds give the same runs), their states on ``sim_time``."""
    from ..sim.master import CoSimulation

    names = scenario.plant.map.state
    count = min(TRAJECTORIES, camp.samples)
    p = camp.plan if camp.plan is not None else scenario_plan(scenario)
    for key, plan in (("closed_loop", p), ("open_loop", open_loop_plan_of(p))):
        with CoSimulation(scenario, plan, plant=plant) as cosim:
            for i in range(count):
                log = cosim.run(sample_seed(camp.seed, i)).log
                t = np.asarray(log.fine_time)
                x = np.asarray(log.fine_state).reshape(len(t), -1)
                for j, s in enumerate(names):
                    entity = f"trajectories/{s}/{key}/{i}"
                    rec.log(
                        entity,
                        rr.SeriesLines(colors=[COLORS[key]], widths=0.5, names=key.replace("_", " ")),
                        static=True,
                    )
                    rec.send_columns(
                        entity,
                        indexes=[rr.TimeColumn("sim_time", duration=t)],
                        columns=rr.Scalars.columns(scalars=x[:, j]),
                    )


def record_campaign(open_sink, scenario: Scenario, camp: Campaign, *, plant: str, trajectories: bool = True) -> None:
    """Log the campaign into a new recording whose sink ``open_sink(rec, blueprint)`` opens."""
    import rerun as rr

    names = scenario.plant.map.state
    rec = rr.RecordingStream("onoff-cosim", recording_id=f"campaign-{scenario.name}-{camp.seed}-{camp.samples}")
    open_sink(rec, campaign_blueprint(names))
    model = scenario.model
    scale = float(np.sqrt(model.W[0, 0] / model.W[1, 1])) if model.n_states >= 2 else 1.0
    summary = camp.summary()
    meta = {"scenario": scenario.name, "source": scenario.source, "versions": package_versions(), **summary}
    rec.log("meta/campaign", rr.TextDocument(dumps(meta, indent=2), media_type="text/plain"), static=True)
    rec.log("meta/scenario", rr.TextDocument(scenario.text or "", media_type="text/plain"), static=True)
    text = (
        f"## Campaign: {scenario.name}, {summary['samples']} samples, seed {summary['seed']}\n\n"
        f"Final states are plotted as ({names[0]} × {scale:.3g}, {names[1] if len(names) > 1 else ''}), "
        "so that the W-weighted cost ellipse at the mean closed-loop cost is a circle; the grey point "
        "is the target. The second tab overlays the first samples' trajectories (timeline sim_time).\n\n"
        f"```json\n{dumps(summary, indent=2)}\n```"
    )
    if model.n_states >= 2:
        _log_plane(rec, rr, scenario, camp, scale)
    edges = _log_costs(rec, rr, camp)
    bins = f"The histograms have {len(edges) - 1} bins of {edges[1]:.3g} from 0 to {edges[-1]:.3g}"
    bins += " (the last holds the rest)."
    rec.log("summary", rr.TextDocument(text + "\n\n" + bins, media_type=rr.MediaType.MARKDOWN), static=True)
    if trajectories:
        _log_trajectories(rec, rr, scenario, camp, plant)
    end_recording(rec, open_sink)


def write_campaign_recording(path: str | Path, scenario: Scenario, camp: Campaign, *, plant: str) -> Path:
    """The campaign's recording at *path*, written atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        record_campaign(RecordingFile(tmp), scenario, camp, plant=plant)
    return path
