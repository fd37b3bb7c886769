"""The command line: JSON interfaces, recordings read back with Rerun, swap-in plants and bad input."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from onoff_cosim.orchestrator.cli.main import main
from onoff_cosim.orchestrator.config.scenario import builtin_scenario_dir
from onoff_cosim.orchestrator.record.run import entity_row_counts


def _json(cli, *argv):
    code, out, err = cli(*argv, "--json")
    assert code == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 1, out  # exactly one JSON object on stdout
    return json.loads(lines[0])


def test_schedule_json_fields(cli):
    out = _json(cli, "schedule", "paper-smsu")
    assert set(out) >= {"scenario", "horizon", "open_loop", "measurements", "updates", "tail_residual"}
    assert set(out["open_loop"]) >= {"sequence", "nominal_cost", "expected_cost", "switches"}
    assert out["horizon"] == 25 and len(out["open_loop"]["sequence"]) == 25
    assert out["measurements"]["times"] == [16]
    assert out["measurements"]["reduced_cost"] == pytest.approx(406.03, abs=0.01)
    assert out["updates"]["times"] == [16]
    assert 1.0 < out["tail_residual"] < 4.0


def test_schedule_measurement_override_and_table(cli):
    out = _json(cli, "schedule", "paper-smsu", "--measurements", "2")
    assert out["measurements"]["times"] == [16, 17]
    code, text, _ = cli("schedule", "paper-tmsu-high")
    assert code == 0 and "(17, 23)" in text and "moved 1 earlier" in text


def test_run_json_and_recording(tmp_path, cli):
    rrd = tmp_path / "r" / "smsu.rrd"
    out = _json(cli, "run", "paper-smsu", "--seed", "4", "--rrd", str(rrd))
    assert set(out) >= {
        "scenario",
        "seed",
        "plant",
        "final_state",
        "cost",
        "measurement_times",
        "update_times",
        "switches",
        "energy",
        "rrd",
    }
    assert out["seed"] == 4 and out["plant"] == "fmu" and out["rrd"] == str(rrd)
    assert set(out["energy"]) == {"sensor_J", "actuator_J"}
    xN = np.array(out["final_state"])
    W = np.diag([5.3e4, 1.0])
    assert out["cost"] == pytest.approx(float((xN - [0.1, 0]) @ W @ (xN - [0.1, 0])), rel=1e-9)
    rows = entity_row_counts(rrd)
    assert rows["/plant/state/theta"] == 250 and rows["/plant/state/omega"] == 250
    assert rows["/input/command"] == 25 and rows["/input/level"] == 250 and rows["/disturbance/w"] == 250
    assert rows["/sensor/theta"] == 1  # rows only at sampling times
    for s in ("theta", "omega"):
        assert rows[f"/estimate/{s}/mean"] == rows[f"/estimate/{s}/upper"] == rows[f"/estimate/{s}/lower"] == 25
        assert rows[f"/nominal/{s}"] == 26 and rows[f"/target/{s}"] == 2
    assert rows["/solver/tail_solve_time_us"] == 1 and rows["/events"] == 2
    assert rows["/energy/sensor_nJ"] == rows["/energy/actuator_nJ"] == 25 and "/summary" in rows
    assert "/meta/run" in rows and "/meta/scenario" in rows
    import pyarrow.parquet as pq

    table = pq.read_table(rrd.with_suffix(".parquet"))
    assert table.num_rows == 25 and "theta_estimate" in table.column_names
    assert not list(rrd.parent.glob(".*partial"))


def test_run_is_deterministic_and_discrete_matches(tmp_path, cli):
    a = _json(cli, "run", "--seed", "9", "--rrd", str(tmp_path / "a.rrd"))
    b = _json(cli, "run", "--seed", "9", "--rrd", str(tmp_path / "b.rrd"))
    d = _json(cli, "run", "--seed", "9", "--rrd", str(tmp_path / "d.rrd"), "--plant", "discrete")
    assert a["final_state"] == b["final_state"] and a["cost"] == b["cost"]
    np.testing.assert_allclose(a["final_state"], d["final_state"], rtol=1e-6)


def test_identify_recovers_the_paper_model(cli):
    out = _json(cli, "identify", "paper-smsu")
    np.testing.assert_allclose(out["A"], [[0.984, 9.795e-5], [-270.343, 0.955]], rtol=1e-6)
    np.testing.assert_allclose(np.ravel(out["B"]), [1.273e-4, 2.527], rtol=1e-6)
    assert out["Ts"] == 1e-4 and out["fit_error"] < 1e-9


def test_swap_in_plant_end_to_end(tmp_path, cli):
    """The second plant: other source, other names, three states, ripple on."""
    scenario = str(builtin_scenario_dir() / "rc-leg.toml")
    ident = _json(cli, "identify", scenario)
    sc_A = np.array(
        [
            [0.986363076912456, 9.796368864447795e-05, 1.2017191696822555e-05],
            [-270.6647413548365, 0.9550010090595991, 0.12353500921979588],
            [0.0, 0.0, 2.061153114851772e-09],
        ]
    )
    np.testing.assert_allclose(np.array(ident["A"])[:2], sc_A[:2], rtol=1e-6)
    assert ident["fit_error"] < 1e-9 and ident["state"] == ["angle", "rate", "v_piezo"]
    out = _json(cli, "run", scenario, "--rrd", str(tmp_path / "rc.rrd"))
    assert out["plant_fmu"]["model_name"] == "PiezoLegRC" and out["error"] is None
    assert out["measurement_times"] == [16] and len(out["final_state"]) == 3
    rows = entity_row_counts(tmp_path / "rc.rrd")
    assert rows["/plant/state/angle"] == 500 and rows["/sensor/angle"] == 1  # h = 5 us


# -- bad input -------------------------------------------------------------------------------------


def _scenario_with(tmp_path, plant_toml: str, name: str = "bad.toml"):
    path = tmp_path / name
    path.write_text('[scenario]\nextends = "paper-smsu"\n' + plant_toml)
    return str(path)


def test_missing_fmu(tmp_path, cli):
    code, out, err = cli("run", _scenario_with(tmp_path, '[plant]\nfmu = "nowhere.fmu"\n'))
    assert code == 2 and out == "" and "nowhere.fmu does not exist" in err and "Traceback" not in err


def test_corrupt_fmu(tmp_path, cli):
    (tmp_path / "junk.fmu").write_bytes(b"not a zip file")
    code, _, err = cli("run", _scenario_with(tmp_path, '[plant]\nfmu = "junk.fmu"\n'))
    assert code == 2 and "not an FMU (not a ZIP archive)" in err


def _rewritten_fmu(src, dst, *, description=None, rename=None):
    """A copy of the FMU *src* at *dst*, its modelDescription.xml passed through ``description``
    (text to text) and its file names through ``rename``: the misbehaving exports of the tests."""
    with zipfile.ZipFile(src) as a, zipfile.ZipFile(dst, "w") as b:
        for item in a.infolist():
            data = a.read(item)
            if item.filename == "modelDescription.xml" and description:
                data = description(data.decode()).encode()
            b.writestr(rename(item.filename) if rename else item.filename, data)
    return dst


def _model_exchange_only(text):
    """The built-in leg's description without its <CoSimulation>: what many tool exports are."""
    start, end = text.index("<CoSimulation"), text.index("</CoSimulation>") + len("</CoSimulation>")
    return text[:start] + text[end:]


_BARE_MAP = '[plant.map]\ncommand = "u"\ndisturbance = "w"\nmeasured = "theta"\nstate = ["theta", "omega"]\n'
_BARE_MAP += 'initial_state = ["theta0", "omega0"]\nswitches = "switches"\n'


def test_model_exchange_only_fmu_runs_like_the_co_simulation_build(tmp_path, cli, piezoleg_fmu):
    """An ME-only export is integrated by CVode at the fine step with the inputs held: the
    same decisions as the CS build, and its end state and cost to 1e-6 relative."""
    _rewritten_fmu(piezoleg_fmu, tmp_path / "me.fmu", description=_model_exchange_only)
    code, out, err = cli("run", "--json", "--rrd", str(tmp_path / "cs.rrd"))
    assert code == 0, err
    cs = json.loads(out)
    scenario = _scenario_with(tmp_path, '[plant]\nfmu = "me.fmu"\n' + _BARE_MAP)
    code, out, err = cli("run", scenario, "--json", "--rrd", str(tmp_path / "me.rrd"))
    assert code == 0, err
    me = json.loads(out)
    assert me["plant_fmu"]["interface"] == "model-exchange" and cs["plant_fmu"]["interface"] == "co-simulation"
    assert me["measurement_times"] == cs["measurement_times"] and me["switches"] == cs["switches"] == 8
    assert me["final_state"] == pytest.approx(cs["final_state"], rel=1e-6)
    assert me["cost"] == pytest.approx(cs["cost"], rel=1e-6)


def test_an_interface_the_fmu_lacks_is_refused(tmp_path, cli, piezoleg_fmu):
    _rewritten_fmu(piezoleg_fmu, tmp_path / "me.fmu", description=_model_exchange_only)
    toml = '[plant]\nfmu = "me.fmu"\ninterface = "co-simulation"\n' + _BARE_MAP
    code, _, err = cli("run", _scenario_with(tmp_path, toml))
    assert code == 2 and "the FMU has no co-simulation interface (it has model-exchange)" in err


def test_missing_mapped_variables_are_all_listed(tmp_path, cli):
    toml = '[plant.map]\nmeasured = "phi"\nstate = ["theta", "speed"]\ninitial_state = ["theta0", "V"]\n'
    code, _, err = cli("run", _scenario_with(tmp_path, toml))
    assert code == 2
    assert "measured: no variable named 'phi'" in err
    assert "state: no variable named 'speed'" in err
    assert "initial_state: 'V' has causality 'output', needs 'parameter'" in err


def test_fmu_error_mid_run_keeps_the_recording(tmp_path, cli):
    scenario = tmp_path / "stop.toml"
    text = (builtin_scenario_dir() / "rc-leg.toml").read_text()
    text = text.replace(
        'fmu = "../fmus/PiezoLegRC"', f'fmu = "{builtin_scenario_dir().parent / "fmus" / "PiezoLegRC"}"'
    )
    text = text.replace("C_piezo = 1e-9", "C_piezo = 1e-9\nangle_stop = 0.05")
    scenario.write_text(text)
    rrd = tmp_path / "stop.rrd"
    code, out, err = cli("run", str(scenario), "--rrd", str(rrd), "--json")
    assert code == 3
    result = json.loads(out)
    assert "mechanical stop" in result["error"] and result["cost"] is None
    assert "the plant failed at step" in err
    rows = entity_row_counts(rrd)  # the recording was closed cleanly and holds what ran
    assert 0 < rows["/plant/state/angle"] < 500
    assert rows["/events"] >= 1


def test_unwritable_output(tmp_path, cli):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, out, err = cli("run", "--rrd", str(blocker / "sub" / "x.rrd"))
    assert code == 2 and out == "" and "cannot create the output folder" in err
    code, _, err = cli("run", "--rrd", str(tmp_path / "x.txt"))
    assert code == 2 and "must end in .rrd" in err


def test_console_script_exit_code_and_no_traceback(tmp_path):
    exe = shutil.which("onoff-cosim")
    cmd = [exe] if exe else [sys.executable, "-m", "onoff_cosim.orchestrator"]
    proc = subprocess.run(cmd + ["schedule", "paper-none"], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "no built-in scenario" in proc.stderr


@pytest.mark.slow
def test_run_takes_rerun_script_arguments(tmp_path):
    """--save writes a second recording; --stdout streams one that Rerun's own reader accepts,
    with the text summary moved to stderr."""
    exe = shutil.which("onoff-cosim")
    cmd = [exe] if exe else [sys.executable, "-m", "onoff_cosim.orchestrator"]
    rrd, saved = tmp_path / "a.rrd", tmp_path / "b.rrd"
    proc = subprocess.run(cmd + ["run", "--rrd", str(rrd), "--save", str(saved)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert entity_row_counts(saved) == entity_row_counts(rrd)
    proc = subprocess.run(cmd + ["run", "--rrd", str(rrd), "--stdout"], capture_output=True)
    assert proc.returncode == 0 and b"final state" in proc.stderr
    streamed = tmp_path / "streamed.rrd"
    streamed.write_bytes(proc.stdout)
    assert entity_row_counts(streamed)["/plant/state/theta"] == 250
    proc = subprocess.run(cmd + ["run", "--rrd", str(rrd), "--stdout", "--json"], capture_output=True, text=True)
    assert proc.returncode == 2 and "choose one" in proc.stderr


def test_run_recording_archetypes_and_timelines(tmp_path, capsys):
    from rerun.chunk import RrdReader

    rrd = tmp_path / "r.rrd"
    assert main(["run", "--rrd", str(rrd)]) == 0
    capsys.readouterr()
    kinds, timelines = {}, {}
    for chunk in RrdReader(str(rrd)).stream():
        batch = chunk.to_record_batch()
        kinds.setdefault(chunk.entity_path, set()).update(f.name for f in batch.schema)
        timelines.setdefault(chunk.entity_path, set()).update(
            n for n in batch.schema.names if n in ("sim_time", "step")
        )
    text = " ".join(sorted(kinds["/sensor/theta"]))
    assert "SeriesPoints" in text  # samples as markers
    assert "SeriesLines" in " ".join(sorted(kinds["/input/level"]))
    assert "TextDocument" in " ".join(sorted(kinds["/summary"]))
    assert timelines["/plant/state/theta"] == {"sim_time", "step"}


def _quirky_fmu(tmp_path, piezoleg_fmu):
    """The built-in leg with an InitialUnknowns detail FMPy's validation refuses (as in some tool
    exports) but that FMPy simulates fine."""
    import re

    def without_initial_unknowns(text):
        return re.sub(r"<InitialUnknowns>.*?</InitialUnknowns>", "", text, flags=re.S)

    return _rewritten_fmu(piezoleg_fmu, tmp_path / "quirky.fmu", description=without_initial_unknowns)


def test_validation_can_be_a_warning(tmp_path, cli, piezoleg_fmu):
    _quirky_fmu(tmp_path, piezoleg_fmu)
    strict = _scenario_with(
        tmp_path,
        '[plant]\nfmu = "quirky.fmu"\n[plant.map]\ncommand = "u"\n'
        'measured = "theta"\nstate = ["theta", "omega"]\ninitial_state = ["theta0", "omega0"]\n'
        'disturbance = "w"\n',
        "strict.toml",
    )
    code, _, err = cli("run", strict, "--rrd", str(tmp_path / "s.rrd"))
    assert code == 2 and "InitialUnknowns does not contain" in err and '[plant] validation = "warn"' in err
    lenient = tmp_path / "lenient.toml"
    lenient.write_text(
        Path(strict).read_text().replace('fmu = "quirky.fmu"', 'fmu = "quirky.fmu"\nvalidation = "warn"')
    )
    code, _, err = cli("run", str(lenient), "--rrd", str(tmp_path / "l.rrd"))
    assert code == 0 and "FMPy validation: ModelStructure/InitialUnknowns" not in err  # one line, not the list
    assert err.count("warning: quirky.fmu: FMPy's validation found ") == 1 and "--verbose lists them" in err
    code, _, err = cli("run", str(lenient), "--rrd", str(tmp_path / "l.rrd"), "--verbose")
    assert code == 0 and "warning: quirky.fmu: FMPy validation: ModelStructure/InitialUnknowns" in err


def test_a_missing_variable_names_the_candidates(tmp_path, cli):
    code, _, err = cli("run", _scenario_with(tmp_path, '[plant.map]\nmeasured = "phi"\n'))
    assert (
        code == 2
        and "no variable named 'phi' (its output or local variables: theta, omega, V, E_act, der(theta), der(omega))"
        in err
    )


def test_a_missing_binary_names_the_platforms_the_fmu_has(tmp_path, cli, piezoleg_fmu):
    def windows_only(name):  # and no sources/ (with them it is built for this platform)
        return name.replace("binaries/linux64/PiezoLeg.so", "binaries/win64/PiezoLeg.dll").replace("sources/", "src/")

    _rewritten_fmu(piezoleg_fmu, tmp_path / "windows-only.fmu", rename=windows_only)
    code, _, err = cli("run", _scenario_with(tmp_path, '[plant]\nfmu = "windows-only.fmu"\n'))
    assert code == 2 and "no binary for this platform (linux64): it has binaries for win64" in err


def test_viewer_arguments_are_rerun_script_arguments():
    """The viewer flags are written out (importing rerun cost the parser 0.7 s); they are the
    pinned rerun-sdk's script_add_args flags exactly, plus --spawn, and parsing needs no rerun."""
    import argparse

    import rerun as rr

    from onoff_cosim.orchestrator.record.run import add_viewer_args

    def flags(add):
        p = argparse.ArgumentParser(add_help=False)
        add(p)
        return {(a.dest, tuple(a.option_strings), type(a).__name__, a.default) for a in p._actions}

    ours, theirs = flags(add_viewer_args), flags(rr.script_add_args)
    extra = {("spawn", ("--spawn",), "_StoreTrueAction", False), ("bind", ("--bind",), "_StoreAction", None)}
    assert ours - theirs == extra and theirs <= ours
    code = (
        "import sys; from onoff_cosim.orchestrator.cli.main import build_parser; build_parser(); "
        "print('rerun' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_identify_refuses_a_fit_that_run_would_refuse(cli):
    """A one-state fit of the two-state leg cannot predict a period's motion of the angle (the
    unseen rate moves it by 9.8e-5 omega a period, the command by 2.5e-3 rad): its model error
    is many times the motion (exit 2 with the error and what to check, not a model that `run`
    then refuses, issue 18)."""
    import re

    from onoff_cosim.plant_fmu import builtin_source_dir

    leg = str(builtin_source_dir("PiezoLeg"))
    code, out, err = cli("identify", leg, "--Ts", "1e-4", "--state", "theta", "--json")
    assert code == 2 and out == ""
    assert "--max-fit-error 0.01" in err and "(theta)" in err
    error = float(re.search(r"relative error of ([0-9.e+-]+)", err).group(1))
    assert error > 1
    limit = str(2 * error)
    code, out, _ = cli("identify", leg, "--Ts", "1e-4", "--state", "theta", "--json", "--max-fit-error", limit)
    assert code == 0 and json.loads(out)["fit_error"] == pytest.approx(error, rel=1e-2)


def test_noise_the_map_cannot_carry_is_refused_unless_the_scenario_says_so(tmp_path, cli):
    """A bare FMU mapped without a disturbance input or initial-state parameters would never see
    the Q draws or the x(0) draws (issue 18; a Dymola campaign had reported 0.0043 against 4.65
    without a word): exit 2 naming both ways out, before any planning. With [plant]
    disturbance = "none" and initial_state = "fixed" it runs, says so once on stderr, and the
    run's JSON, its recording's summary and the campaign's summary state it."""
    from onoff_cosim.plant_fmu import builtin_fmu

    bare = (
        '[scenario]\nextends = "paper-smsu"\n'
        f'[plant]\nfmu = "{builtin_fmu("PiezoLeg")}"\n'
        '[plant.map]\ncommand = "u"\nmeasured = "theta"\nstate = ["theta", "omega"]\n'
    )
    path = tmp_path / "bare.toml"
    path.write_text(bare)
    code, out, err = cli("run", str(path), "--rrd", str(tmp_path / "r.rrd"))
    assert code == 2 and out == "" and not (tmp_path / "r.rrd").exists() and "planning" not in err
    assert "names no disturbance input, so the disturbance draws ([noise] Q = [10.]) never reach" in err
    assert '[plant] disturbance = "none"' in err and '[plant] initial_state = "fixed"' in err
    path.write_text(bare.replace("[plant.map]", 'disturbance = "none"\ninitial_state = "fixed"\n[plant.map]'))
    code, out, err = cli("run", str(path), "--rrd", str(tmp_path / "r.rrd"), "--json")
    assert code == 0 and err.count('[plant] disturbance = "none": the disturbance draws') == 1
    assert err.count('[plant] initial_state = "fixed": the plant starts where its FMU starts') == 1
    said = {"disturbance": "none", "initial_state": "fixed", "start": "set"}
    assert json.loads(out)["plant_fmu"]["plant_noise"] == said
    code, _, err = cli("montecarlo", str(path), "--samples", "4", "--quiet", "--out", str(tmp_path / "mc"))
    summary = json.loads((tmp_path / "mc" / "summary.json").read_text())
    assert code == 0 and err.count('disturbance = "none"') == 1 and err.count('initial_state = "fixed"') == 1
    assert summary["plant_noise"] == said
    code, _, err = cli("run", "--rrd", str(tmp_path / "leg.rrd"))  # the built-in map carries both
    assert code == 0 and "names no" not in err and "none" not in err


def test_the_recording_says_what_ran_not_only_what_the_scenario_says(tmp_path, cli):
    """--objective closed-loop moves paper-tmsu-high's plan away from the times its description
    names: the JSON and the recording's summary state the objective and the times that ran,
    the description is marked as the scenario's (issue 22)."""
    from onoff_cosim.orchestrator.config import load_scenario
    from onoff_cosim.orchestrator.record.run import _summary_markdown

    out = _json(
        cli,
        "run",
        "paper-tmsu-high",
        "--objective",
        "closed-loop",
        "--plant",
        "discrete",
        "--rrd",
        str(tmp_path / "r.rrd"),
    )
    assert out["objective"] == "closed-loop" and out["measurement_times"] == [15, 17]
    from onoff_cosim.orchestrator.sim.master import RunResult

    fields = {k: out[k] for k in ("scenario", "seed", "plant", "cost", "switches", "objective")}
    result = RunResult(
        **fields,
        final_state=None,
        measurement_times=(15, 17),
        update_times=(17,),
        sensor_J=0.0,
        actuator_J=0.0,
        ip_solved=0,
        tail_proven=True,
        log=None,
        nominal=np.zeros(25),
        tail_costs={},
    )
    text = _summary_markdown(load_scenario("paper-tmsu-high"), result, None)
    assert "This run measured at [15, 17], updated at [17], planned for the closed-loop objective." in text
    assert "The scenario's description: " in text and "| objective | closed-loop |" in text


def test_inspect_shows_a_recording_without_the_viewer(tmp_path, cli):
    """inspect reads a run's recording with Rerun's reader: its summary text and every entity
    with its rows (25 periods of the command, 250 fine steps of the state); a file that is not
    a recording is exit 2 naming it."""
    rrd = tmp_path / "r.rrd"
    _json(cli, "run", "--rrd", str(rrd))
    got = _json(cli, "inspect", str(rrd))
    assert got["summary"].startswith("## paper-smsu, seed 0")
    assert got["entities"]["/input/command"]["rows"] == 25 and got["entities"]["/plant/state/theta"]["rows"] == 250
    code, out, _ = cli("inspect", str(rrd))
    assert code == 0 and "/plant/state/theta" in out and "250 rows" in out and "This run measured at [16]" in out
    (tmp_path / "x.rrd").write_text("not a recording")
    code, _, err = cli("inspect", str(tmp_path / "x.rrd"))
    assert code == 2 and "x.rrd: not a Rerun recording" in err


def test_schedule_and_run_say_what_the_interim_decision_did(tmp_path, cli):
    """paper-tmsu-high planned for the closed loop: schedule's JSON holds the table (edges
    ascending, one choice more than edges), and a run says which inputs it applied at 15-16,
    the ones the table gives for the measurement's innovation."""
    scenario = tmp_path / "tmsu.toml"
    scenario.write_text('[scenario]\nextends = "paper-tmsu-high"\n[planning]\nobjective = "closed-loop"\n')
    d = _json(cli, "schedule", str(scenario))["interim"]
    assert d["measurement"] == 15 and d["inputs"] == [15, 16] and d["predicted_cost"] <= 1436
    assert len(d["choices"]) == len(d["edges"]) + 1 and d["edges"] == sorted(d["edges"])
    rrd = str(tmp_path / "run.rrd")
    run = _json(cli, "run", str(scenario), "--plant", "discrete", "--seed", "3", "--rrd", rrd)
    assert run["interim"]["inputs"] == [15, 16] and run["interim"]["applied"] in d["choices"]
    code, out, _ = cli("run", str(scenario), "--plant", "discrete", "--seed", "3", "--rrd", rrd)
    assert code == 0 and "interim           inputs 15-16 from the innovation at 15: " in out
    assert entity_row_counts(rrd)["/events"] == 4  # two measurements, the interim decision, the update
