"""Write ``campaign_reference.json``: the per-sample columns of a few small FMU campaigns.

    python tests/data/make_campaign_reference.py

The file was written once, by the code before the campaign's speed work (issue 34), and
``tests/orchestrator/test_campaign_reference.py`` holds every later version to it: the same
seed must give the same numbers, bit for bit (floats kept as their repr, NaN as null).
Run it again only when a change is meant to move the numbers, and say so in the commit.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

#: (scenario, samples, seed, objective): chunks of 50 and a part chunk; one and two
#: measurements, one and two updates, the paper's and the closed-loop objective.
CASES = (
    ("paper-smsu", 120, 3, None),
    ("paper-tmsu", 60, 11, None),
    ("paper-tmtu-high", 60, 7, None),
    ("paper-smsu", 60, 5, "closed-loop"),
)


def case_key(scenario: str, samples: int, seed: int, objective) -> str:
    return f"{scenario}/{samples}/{seed}/{objective or 'scenario'}"


def columns(camp) -> dict:
    """The campaign's rows as JSON lists (floats by repr, NaN as None)."""

    def value(v):
        v = float(v)
        return None if v != v else v

    return {k: np.vectorize(value, otypes=[object])(np.asarray(v, dtype=float)).tolist() for k, v in camp.rows.items()}


def campaign(scenario: str, samples: int, seed: int, objective, out: Path):
    from onoff_cosim.orchestrator.campaign.runner import run_campaign

    return run_campaign(scenario, samples=samples, seed=seed, objective=objective, out_dir=out, progress=False)


def main() -> None:
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, case in enumerate(CASES):
            result[case_key(*case)] = columns(campaign(*case, Path(tmp) / str(i)))
    path = Path(__file__).with_name("campaign_reference.json")
    path.write_text(json.dumps(result, indent=None, separators=(",", ":")) + "\n")
    print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
