"""What `schedule` says of a plan: the headings and figures match the objective that made it."""

from __future__ import annotations

import json


def test_a_paper_plan_prints_the_open_loop_of_eq_17_with_its_certificate(cli):
    code, out, _ = cli("schedule", "paper-smsu")
    assert code == 0 and "Step 1  open loop (eq. 17)" in out
    code, out, _ = cli("schedule", "paper-smsu", "--json")
    ol = json.loads(out)["open_loop"]
    assert code == 0 and ol["lower_bound"] is not None and ol["gap"] is not None
    assert ol["lower_bound"] <= ol["objective"] + 1e-9 and 0 <= ol["gap"] <= ol["gap_limit"] + 1e-12


def test_a_closed_loop_plan_names_its_nominal_sequence_and_claims_no_open_loop_gap(cli):
    """The closed-loop objective chooses the nominal sequence with the times (Step 2), so it is
    not eq. (17)'s open loop, has no open-loop lower bound and so no gap; the search line gives
    the time choosing the nominal sequences too (it was the larger part, and went unsaid)."""
    code, out, _ = cli("schedule", "paper-tmsu-high", "--objective", "closed-loop")
    assert code == 0, out
    assert "Step 1  nominal sequence (chosen with the times for the closed-loop cost)" in out
    assert "Step 1  open loop" not in out
    assert "choosing the candidates' nominal sequences" in out
    assert "no causal policy with 2 measurements expects less" in out
    code, out, _ = cli("schedule", "paper-tmsu-high", "--objective", "closed-loop", "--json")
    ol = json.loads(out)["open_loop"]
    assert code == 0 and ol["lower_bound"] is None and ol["gap"] is None and ol["proven"] is False
