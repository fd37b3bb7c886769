"""Validation of the design model: every failure names its field."""

from __future__ import annotations

import numpy as np
import pytest

from onoff_cosim.controller.model import ModelError


@pytest.mark.parametrize(
    ("changes", "field", "match"),
    [
        ({"A": [[1.0, 2.0, 3.0]]}, "A", "must be square"),
        ({"A": [[np.nan, 0.0], [0.0, 1.0]]}, "A", "must be finite"),
        ({"B": [[1.0], [2.0], [3.0]]}, "B", r"shape \(2, 1\)"),
        ({"C": [[1.0, 0.0, 0.0]]}, "C", "2 columns"),
        ({"Q": [[1.0, 0.0], [0.0, 1.0]]}, "Q", "1 x 1"),
        ({"Q": -1.0}, "Q", "positive semidefinite"),
        ({"R": [[1.0, 0.0], [0.0, 1.0]]}, "R", "1 x 1"),
        ({"P0": [[1.0, 2.0], [0.0, 1.0]]}, "P0", "symmetric"),
        ({"P0": np.diag([1.0, -1.0])}, "P0", "positive semidefinite"),
        ({"W": np.diag([1.0, 0.0])}, "W", "positive definite"),
        ({"xd": [0.1]}, "xd", "2 entries"),
        ({"N": 0}, "N", "integer >= 1"),
        ({"N": 2.5}, "N", "integer >= 1"),
        ({"levels": (20.0, 20.0)}, "levels", "must differ"),
        ({"levels": (0.0,)}, "levels", "two finite numbers"),
        ({"Ts": -1.0}, "Ts", "positive"),
    ],
)
def test_bad_models_name_the_field(paper_model, changes, field, match):
    with pytest.raises(ModelError, match=match) as info:
        paper_model(**changes)
    assert info.value.field == field
    assert str(info.value).startswith(f"{field}:")


def test_bw_defaults_to_b_and_arrays_are_read_only(leg):
    assert np.array_equal(leg.Bw, leg.B)
    with pytest.raises(ValueError):
        leg.A[0, 0] = 1.0


@pytest.mark.parametrize(
    ("times", "match"),
    [((3, 25), r"steps \[25\] are outside 0..24"), ((4, 4), "distinct"), ((1.5,), "integer steps")],
)
def test_bad_schedules(leg, times, match):
    with pytest.raises(ModelError, match=match):
        leg.check_times(times)


def test_measurement_count_bounded_by_horizon(leg):
    with pytest.raises(ModelError, match="26 measurements do not fit"):
        leg.check_measurement_count(26)


def test_input_columns_match_the_definition(leg):
    g = leg.input_columns()
    for i in (0, 7, 24):
        expect = np.linalg.matrix_power(leg.A, 24 - i) @ leg.B[:, 0] * 20.0
        np.testing.assert_allclose(g[i], expect, rtol=1e-12)
