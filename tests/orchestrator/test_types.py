"""A plant in FMI 3.0's other types (tests/fmus/Typed) runs like the built-in leg; what
cannot work (arrays, levels outside the type) is refused before the run with exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

TYPED = Path(__file__).resolve().parents[1] / "fmus" / "Typed"


def _scenario(tmp_path, extra: str = "", version: int = 3) -> str:
    path = tmp_path / f"typed{version}.toml"
    path.write_text(f'[scenario]\nextends = "paper-smsu"\n[plant]\nfmu = "{TYPED}"\nfmi_version = {version}\n{extra}')
    return str(path)


def test_enumeration_float32_and_uint64_plant_runs_like_the_builtin_leg(tmp_path, cli):
    code, out, err = cli("run", "paper-smsu", "--json", "--rrd", str(tmp_path / "leg.rrd"))
    assert code == 0, err
    leg = json.loads(out)
    code, out, err = cli("run", _scenario(tmp_path), "--json", "--rrd", str(tmp_path / "typed.rrd"))
    assert code == 0, err
    typed = json.loads(out)
    assert typed["plant_fmu"]["fmi_version"] == "3.0"
    # the same decisions; only theta passes through Float32 (measured and read back), so
    # the end state agrees to a few Float32 ulps and the switch count (UInt64) exactly
    assert typed["measurement_times"] == leg["measurement_times"] and typed["switches"] == leg["switches"] == 8
    assert typed["final_state"] == pytest.approx(leg["final_state"], rel=1e-6)
    assert typed["cost"] == pytest.approx(leg["cost"], rel=1e-6)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ('[plant.map]\nstate = ["x", "omega"]\n', "[plant.map] state: 'x' is an array variable"),
        ("[plant.map]\ncommand_levels = [0, 2]\n", "needs one of its item values [0, 1], got 2"),
        (
            "[plant.parameters]\npolarity = 300\n",
            "[plant.parameters] polarity = 300: 'polarity' is Int8: needs a value in [-128, 127]",
        ),
    ],
    ids=["array", "enumeration-level", "int8-range"],
)
def test_what_the_types_cannot_hold_is_refused_before_the_run(tmp_path, cli, extra, message):
    code, out, err = cli("run", _scenario(tmp_path, extra), "--rrd", str(tmp_path / "r.rrd"))
    assert code == 2 and message in err and "Traceback" not in err
    assert not (tmp_path / "r.rrd").exists()
