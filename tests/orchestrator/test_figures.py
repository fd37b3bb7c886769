"""The report's figures hold the numbers they claim (the data drawn, not the file size)."""

from __future__ import annotations

import numpy as np
import pytest

from onoff_cosim.controller.lut import build_lookup_table
from onoff_cosim.controller.noise import draw_noise
from onoff_cosim.controller.objective import reduced_objective
from onoff_cosim.controller.openloop import open_loop_plan
from onoff_cosim.orchestrator.paper.figures import (
    energy_figure,
    heatmap_figure,
    lookup_table_figure,
    save_figure,
    single_measurement_figures,
)


def test_fig7_heatmap_has_its_minimum_at_16_17(leg):
    """Fig. 7: the reduced objective over pairs; docs/paper-readings.md: best (16, 17) at 351.0 (paper 349.5)."""
    fig = heatmap_figure(leg, "Fig. 7")
    grid = np.ma.filled(fig.axes[0].images[0].get_array(), np.nan).astype(float)
    assert np.isnan(grid[np.triu_indices(leg.N)]).all()  # only pairs T1 < T2 are drawn (row T2, column T1)
    j, i = np.unravel_index(np.nanargmin(grid), grid.shape)
    assert (i, j) == (16, 17)
    assert grid[j, i] == pytest.approx(351.0, abs=0.05)
    assert grid[20, 3] == pytest.approx(reduced_objective(leg, (3, 20)), rel=1e-12)


def test_figs_3_to_5_draw_the_reduced_objective(leg):
    full = leg.with_(C=np.eye(2), R=np.zeros((2, 2)))
    figs = single_measurement_figures(leg, full, seed=0, samples=300)
    (line,) = figs["fig5"].axes[0].get_lines()[:1]
    assert np.array_equal(line.get_xdata(), np.arange(25))
    assert line.get_ydata()[16] == pytest.approx(406.0, abs=0.05)  # docs/paper-readings.md: one measurement best at 16
    assert int(np.argmin(line.get_ydata())) == 16 and "minimum at 16" in figs["fig5"].axes[0].get_title()
    eq22 = figs["fig4"].axes[0].get_lines()[0].get_ydata()
    assert np.all(np.diff(eq22) < 0)  # eq. (22) falls towards N - 1
    with_tail = figs["fig4"].axes[0].get_lines()[1].get_ydata()
    assert np.all(with_tail[14:] >= eq22[14:])  # the tail residual only adds (steps 22-24 jump)
    assert with_tail[-1] > 450  # Fig. 4: above 450 once too few inputs are left


def _fresh_measurements(model, bits, Tl, n):
    """y(T_l) = C x(T_l) + v simulated from the open-loop motion (x0, w and v drawn), not from its law."""
    draws = draw_noise(model, np.random.default_rng(12), n)
    x = draws.x0.copy()
    for k in range(Tl):
        x = x @ model.A.T + model.B[:, 0] * model.levels[int(bits[k])] + draws.w[:, k] @ model.Bw.T
    return x @ model.C[0] + draws.v[:, Tl, 0]


def test_fig11_partition_and_coverage(leg):
    lut = build_lookup_table(leg, open_loop_plan(leg).bits, 16, 19, samples=300, seed=0)
    fig = lookup_table_figure(lut)
    partition, coverage = fig.axes
    assert len(partition.patches) == len(lut.index)  # one bar per interval of the measured value
    widths = sum(p.get_width() for p in partition.patches)
    assert widths == pytest.approx(lut.y_range[1] - lut.y_range[0], rel=1e-12)
    heights = np.array([p.get_height() for p in partition.patches])
    assert heights.sum() == pytest.approx(1.0, abs=1e-12)  # the sub-ranges cover the measurement's whole law
    # each bar is the sub-range's probability: fresh measurements from the same law fall in it that often
    ys = _fresh_measurements(leg, open_loop_plan(leg).bits, 16, 200_000)
    freq = np.bincount(np.searchsorted(lut.breakpoints, ys, side="right"), minlength=len(lut.index)) / len(ys)
    np.testing.assert_allclose(heights, freq, atol=4e-3)  # 200k draws: about 1e-3 standard error at most
    ys = coverage.get_lines()[0].get_ydata()
    assert ys[-1] == pytest.approx(1.0) and np.all(np.diff(ys) >= 0)


def test_energy_figure_and_saved_png(tmp_path):
    rows = [
        {"measurements": a, "total_J": t, "mean_cost": c, "stderr": 2.0}
        for a, t, c in [(0, 1.4e-6, 700.0), (1, 2.1e-6, 410.0), (2, 2.6e-6, 352.0)]
    ]
    fig = energy_figure({"sensing_energy": rows})
    xs = np.asarray(fig.axes[0].get_lines()[0].get_xdata(), dtype=float)
    np.testing.assert_allclose(xs, [1400.0, 2100.0, 2600.0])  # nJ
    name = save_figure(fig, tmp_path / "pareto.png")
    import matplotlib.image

    img = matplotlib.image.imread(tmp_path / name)
    assert img.shape[0] > 300 and img.shape[1] > 400 and img[..., :3].std() > 0.05  # a drawing, not a blank
    assert [p.name for p in tmp_path.iterdir()] == ["pareto.png"]
