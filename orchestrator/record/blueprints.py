"""How recordings look in Rerun's viewer: series styles and the default blueprints (code, shipped in the file)."""

from __future__ import annotations

__all__ = ["COLORS", "campaign_blueprint", "run_blueprint"]

#: One colour per role, used by every recording (the ±2σ band takes the estimate's, lighter).
COLORS = {
    "plant": [40, 110, 230],
    "estimate": [230, 130, 30],
    "band": [245, 190, 130],
    "nominal": [60, 160, 60],
    "target": [120, 120, 120],
    "measurement": [215, 40, 40],
    "level": [110, 80, 200],
    "disturbance": [60, 170, 170],
    "command": [30, 30, 30],
    "sensor_energy": [215, 40, 40],
    "actuator_energy": [110, 80, 200],
    "solver": [60, 60, 60],
    "closed_loop": [40, 110, 230],
    "open_loop": [230, 130, 30],
}


def _state_view(rrb, s: str, *, unit: str | None):
    title = f"{s} [{unit}]" if unit else s
    contents = [f"plant/state/{s}", f"estimate/{s}/**", f"nominal/{s}", f"target/{s}", f"sensor/{s}"]
    return rrb.TimeSeriesView(origin="/", name=title, contents=contents)


def run_blueprint(state_names, units: dict | None = None, *, energy_unit: str = "nJ", level_unit: str | None = None):
    """Two tabs. ``run`` (on ``sim_time``): each state with the estimate's band, the
    nominal, the target and the samples; the applied input level (``input/level``: the
    command's level plus w, in ``level_unit`` where the scenario or the FMU says it; the leg's
    volts, a heater's kW) and the disturbance as step signals at the fine step; the command
    in its own small panel; energy (in ``energy_unit``) and the tail solve time in µs, each
    with its own axis; the run summary and the events.
    ``control steps``: the estimates, command and events, for the ``step`` timeline."""
    import rerun.blueprint as rrb

    units = units or {}
    states = [_state_view(rrb, s, unit=units.get(s)) for s in state_names]
    command = rrb.TimeSeriesView(
        origin="/",
        name="command (OFF 0, ON 1)",
        contents=["input/command"],
        axis_y=rrb.ScalarAxis(range=(-0.1, 1.1), zoom_lock=True),
    )
    title = f"input level [{level_unit}]" if level_unit else "input level"
    volts = rrb.TimeSeriesView(origin="/", name=title, contents=["input/level", "disturbance/**"])
    energy = rrb.TimeSeriesView(origin="/", name=f"energy [{energy_unit}]", contents=["energy/**"])
    solver = rrb.TimeSeriesView(origin="/", name="tail solve time [µs]", contents=["solver/tail_solve_time_us"])
    side = rrb.Vertical(
        rrb.TextDocumentView(origin="summary", name="run summary"),
        rrb.TextLogView(origin="events", name="events"),
        row_shares=[2, 1],
    )
    run = rrb.Horizontal(
        rrb.Vertical(
            rrb.Horizontal(*states),
            rrb.Horizontal(volts, command, column_shares=[2, 1]),
            rrb.Horizontal(energy, solver),
            row_shares=[3, 2, 1],
        ),
        side,
        column_shares=[4, 1],
        name="run (sim_time)",
    )
    steps = rrb.Vertical(
        rrb.Horizontal(*[_state_view(rrb, s, unit=units.get(s)) for s in state_names]),
        rrb.Horizontal(command, rrb.TextLogView(origin="events", name="events")),
        name="control steps (step)",
    )
    return rrb.Blueprint(
        rrb.Tabs(run, steps, active_tab=0),
        rrb.TimePanel(timeline="sim_time", state="collapsed"),
        collapse_panels=True,
    )


def campaign_blueprint(state_names):
    """The campaign: final states in the plane of the first two states with the target and the
    mean-cost ellipse, the cost histograms, the running mean with its band against samples,
    the first trajectories on ``sim_time``, and the summary."""
    import rerun.blueprint as rrb

    first = state_names[0]
    plane = rrb.Spatial2DView(origin="final_state", name="final states (closed loop blue, open loop orange)")
    hist = rrb.Horizontal(
        rrb.BarChartView(origin="cost/histogram/closed_loop", name="cost histogram, closed loop"),
        rrb.BarChartView(origin="cost/histogram/open_loop", name="cost histogram, open loop"),
    )
    running = rrb.TimeSeriesView(origin="cost/running_mean", name="running mean cost ± 2 se, against samples")
    overview = rrb.Horizontal(
        rrb.Vertical(plane, hist, row_shares=[3, 2]),
        rrb.Vertical(running, rrb.TextDocumentView(origin="summary", name="campaign summary"), row_shares=[1, 1]),
        column_shares=[3, 2],
        name="campaign (timeline: sample)",
    )
    paths = rrb.Vertical(
        *[rrb.TimeSeriesView(origin=f"trajectories/{s}", name=f"{s}: first samples") for s in state_names],
        name=f"first trajectories (timeline: sim_time) — {first} …",
    )
    return rrb.Blueprint(
        rrb.Tabs(overview, paths, active_tab=0),
        rrb.TimePanel(timeline="sample", state="collapsed"),
        collapse_panels=True,
    )
