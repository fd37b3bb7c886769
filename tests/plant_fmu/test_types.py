"""FMI 3.0's other types through their own calls (tests/fmus/Typed): Float32, Int8, UInt64,
Enumeration; array variables refused; integers checked against their type before ctypes
could wrap them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from onoff_cosim.plant_fmu import CoSimulationFMU, FMUStepError, builtin_fmu
from onoff_cosim.plant_fmu.build import ensure_built
from onoff_cosim.plant_fmu.fmu import FMUError, VariableRole, check_variables, inspect_fmu

TYPED = Path(__file__).resolve().parents[1] / "fmus" / "Typed"


@pytest.fixture(scope="module")
def typed3(_fmu_cache):
    return ensure_built(TYPED, fmi_version=3)


def _drive(fmu, periods=25, h=1e-5):
    """The same inputs as the built-in leg's FMI 2/3 agreement test: u on every third period."""
    for k in range(periods):
        fmu.set("u", int(k % 3 == 0))
        fmu.set("w", 0.5 * k)
        for j in range(10):
            fmu.do_step((10 * k + j) * h, h)
    return fmu.getter(["theta", "omega"])(), fmu.get("switches")


def test_typed_variables_match_the_builtin_leg(typed3):
    info = inspect_fmu(typed3)
    assert {n: info.variables[n].type for n in ("u", "w", "theta", "switches", "polarity")} == {
        "u": "Enumeration",
        "w": "Float32",
        "theta": "Float32",
        "switches": "UInt64",
        "polarity": "Int8",
    }
    with CoSimulationFMU(builtin_fmu("PiezoLeg", fmi_version=3)) as leg:
        leg.start({"theta0": 0.01, "omega0": -3.0})
        want, want_switches = _drive(leg)
    with CoSimulationFMU(typed3) as fmu:
        fmu.start({"theta0": 0.01, "omega0": -3.0})
        got, switches = _drive(fmu)
    # w = 0.5 k is exact in Float32 and the state is double inside: only theta's Float32
    # output rounds (half an ulp of 2^-24 relative); omega (Float64) is bit-for-bit
    assert got[1] == want[1]
    assert got[0] == pytest.approx(want[0], rel=2**-24)
    assert got[0] == float(np.float32(want[0]))
    assert switches == want_switches == 9


def test_int8_parameter_and_enumeration_input(typed3):
    with CoSimulationFMU(typed3) as fmu:
        fmu.start({"polarity": -1})
        assert fmu.get("polarity") == -1
        fmu.set("u", 1)
        fmu.do_step(0.0, 1e-4)
        theta_neg = fmu.get("theta")
        fmu.start({"polarity": 1})
        fmu.set("u", 1)
        fmu.do_step(0.0, 1e-4)
        assert theta_neg == -fmu.get("theta") and theta_neg != 0.0


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("polarity", 300, "is Int8: needs a value in [-128, 127], got 300"),
        ("polarity", 1.5, "is Int8: needs an integer, got 1.5"),
        ("u", 2, "is an Enumeration: needs one of its item values [0, 1], got 2"),
    ],
)
def test_out_of_range_integers_are_refused_before_the_call(typed3, name, value, message):
    with CoSimulationFMU(typed3) as fmu:
        with pytest.raises(FMUError, match=message.replace("[", r"\[").replace("]", r"\]")):
            if name == "polarity":
                fmu.start({name: value})
            else:
                fmu.start()
                fmu.set(name, value)


def test_a_failing_typed_call_is_an_fmu_error_with_the_log_line(typed3):
    with CoSimulationFMU(typed3) as fmu:
        fmu.start()
        # the Float32 theta read by the wrong call reaches no variable: the FMU refuses, and says so
        with pytest.raises(FMUStepError, match="value reference 13 is not a Float64"):
            fmu._call("reading theta", fmu._fmu.getFloat64, [13])
        with pytest.raises(FMUStepError, match="u must be Off \\(0\\) or On \\(1\\)"):
            fmu._call("setting u", fmu._fmu.setInt64, [11], [5])


def test_array_variables_are_refused_by_the_check(typed3):
    info = inspect_fmu(typed3)
    problems = check_variables(info, [VariableRole("[plant.map] state", "x", ("output",), ("real",))], validate=False)
    assert problems == [
        "[plant.map] state: 'x' is an array variable (FMI 3.0 <Dimension>); arrays are not supported: map "
        "scalar variables (an export's per-element variables, if it has them)"
    ]
