"""``report.rrd``: Table I and the curves and heat maps of Figs. 3-8 as Rerun views.

The figures are read for what they draw (each line's data, each image's array), so the
recording and the PNGs of the report cannot disagree.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from onoff_cosim.plant_fmu import atomic_path

from .run import RecordingFile, end_recording

__all__ = ["RECORDED_FIGURES", "write_report_recording"]

#: The report's figures that go into the recording (curves over a step index, and heat maps).
RECORDED_FIGURES = ("fig3", "fig4", "fig5", "fig6", "fig7", "fig8")


def _plain(label: str) -> str:
    """A matplotlib label without its TeX markup ($T_{l1}$ -> T_l1)."""
    return re.sub(r"[${}]", "", label or "")


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_") or "series"


def _log_figure(rec, rr, key: str, fig) -> list:
    """One figure's lines as series on the ``step`` timeline, its images as tensors; the views."""
    import rerun.blueprint as rrb
    from matplotlib.colors import to_rgba

    ax = fig.axes[0]
    title = _plain(ax.get_title()) or key
    views = []
    for image in ax.images:
        grid = np.ma.filled(np.asarray(image.get_array(), dtype=float), np.nan)
        if image.origin == "lower":  # drawn bottom-up in the PNG: the same way up here
            grid = grid[::-1]
        rows, cols = _plain(ax.get_ylabel()) or "row", _plain(ax.get_xlabel()) or "column"
        rec.log(f"{key}/heat_map", rr.Tensor(grid, dim_names=[f"{rows} (top: last)", cols]), static=True)
        views.append(rrb.TensorView(origin=f"{key}/heat_map", name=f"{title} (rows: {rows})"))
    lines = [ln for ln in ax.get_lines() if len(np.atleast_1d(ln.get_xdata())) > 2]
    for i, line in enumerate(lines):
        x = np.asarray(line.get_xdata(), dtype=float)
        y = np.asarray(line.get_ydata(), dtype=float)
        label = line.get_label() if not line.get_label().startswith("_") else f"series {i}"
        entity = f"{key}/{_slug(label)}"
        rgba = [int(round(255 * c)) for c in to_rgba(line.get_color())]  # the PNG's colour, so they read alike
        rec.log(entity, rr.SeriesLines(names=label, colors=[rgba]), static=True)
        rec.send_columns(
            entity, indexes=[rr.TimeColumn("step", sequence=x.astype(np.int64))], columns=rr.Scalars.columns(scalars=y)
        )
    if lines:
        views.append(rrb.TimeSeriesView(origin=key, name=f"{title} (against {_plain(ax.get_xlabel())})"))
    return views


def write_report_recording(path: str | Path, figures: dict, table_markdown: str) -> Path:
    """Write ``report.rrd``: Table I as a markdown document and Figs. 3-8 as views (atomically)."""
    import rerun as rr
    import rerun.blueprint as rrb

    path = Path(path)
    rec = rr.RecordingStream("onoff-cosim", recording_id="reproduce-report")
    views = []
    with atomic_path(path) as tmp:
        sink = RecordingFile(tmp)
        sink(rec)
        rec.log("table1", rr.TextDocument(table_markdown, media_type=rr.MediaType.MARKDOWN), static=True)
        for key in RECORDED_FIGURES:
            if key in figures:
                views += _log_figure(rec, rr, key, figures[key])
        blueprint = rrb.Blueprint(
            rrb.Horizontal(
                rrb.TextDocumentView(origin="table1", name="Table I"),
                rrb.Grid(*views),
                column_shares=[2, 3],
            ),
            rrb.TimePanel(timeline="step", state="collapsed"),
            collapse_panels=True,
        )
        rec.send_blueprint(blueprint)
        end_recording(rec, sink)
    return path
