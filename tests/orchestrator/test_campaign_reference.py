"""A campaign's numbers for a seed do not move: small FMU campaigns against the reference
written by the code before the speed work of issue 34 (``tests/data/make_campaign_reference.py``)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

_DATA = Path(__file__).parents[1] / "data"
_spec = importlib.util.spec_from_file_location("make_campaign_reference", _DATA / "make_campaign_reference.py")
ref = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ref)
_REFERENCE = json.loads((_DATA / "campaign_reference.json").read_text())


@pytest.mark.parametrize("case", ref.CASES, ids=[ref.case_key(*c) for c in ref.CASES])
def test_a_campaign_gives_the_reference_numbers_bit_for_bit(tmp_path, case):
    camp = ref.campaign(*case, tmp_path / "mc")
    want = _REFERENCE[ref.case_key(*case)]
    assert ref.columns(camp) == want
    table = pq.read_table(tmp_path / "mc" / "samples.parquet").to_pydict()  # what the file holds
    for key, values in want.items():
        values = np.array(values, dtype=float)
        stored = np.column_stack([table[f"{key}_{j}"] for j in range(values.shape[1])]) if values.ndim == 2 else None
        got = np.array(table[key], dtype=float) if stored is None else stored
        np.testing.assert_array_equal(got, values, err_msg=key)
