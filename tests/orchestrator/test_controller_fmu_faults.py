"""A controller FMU in the loop that lies or fails (issue 29, item 2): it is identified by its
instantiation token, not by a ``<Plan>`` a user can paste; when it aborts, hangs or commands
something other than 0/1, the run ends with exit 3 naming the controller FMU (not the plant)."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

import pytest

from onoff_cosim.orchestrator.cli.main import main
from onoff_cosim.orchestrator.config.plans import scenario_plan
from onoff_cosim.orchestrator.config.scenario import load_scenario
from onoff_cosim.orchestrator.export.controller import ControllerPlan
from onoff_cosim.orchestrator.export.fmu import write_model_folder
from onoff_cosim.orchestrator.export.package import export_controller
from onoff_cosim.plant_fmu import build_fmu


def _export(folder: Path, name: str):
    scenario = load_scenario(name)
    p = scenario_plan(scenario, cache=False)
    plan = ControllerPlan(scenario.model, p.open_loop.bits, p.measurement_times, p.updates.times)
    summary = export_controller(folder / name, name, plan, about={"scenario": name})
    return plan, summary


@pytest.fixture(scope="module")
def smsu(tmp_path_factory):
    return _export(tmp_path_factory.mktemp("ctl"), "paper-smsu")


def _rebuilt(tmp: Path, smsu, patch: str, marker: str) -> Path:
    """paper-smsu's controller FMU (FMI 2.0) built again from its own sources with ``patch``
    put before ``marker`` in model.c: the same plan, the same token, code that misbehaves."""
    plan, summary = smsu
    export_dir = Path(summary["out"])
    source = tmp / "model"
    ident = summary["name"]
    write_model_folder(source, export_dir, ident, plan.model, "a misbehaving controller", summary["plan"], plan.token())
    model_c = source / "model.c"
    text = model_c.read_text()
    assert marker in text
    model_c.write_text(text.replace(marker, patch + marker, 1))
    out = tmp / "bad_controller-fmi2.fmu"
    build_fmu(source, out, fmi_version=2)
    return out


def _described(fmu: Path, out: Path, edit) -> Path:
    """A copy of ``fmu`` whose modelDescription.xml is ``edit(bytes)``, its binary untouched."""
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            zout.writestr(item, edit(data) if item.filename == "modelDescription.xml" else data)
    return out


def _run(capsys, tmp_path, fmu, *extra):
    rrd = tmp_path / "run.rrd"
    code = main(["run", "paper-smsu", "--controller", str(fmu), "--rrd", str(rrd), *extra])
    return code, capsys.readouterr().err, rrd


def test_a_pasted_plan_annotation_does_not_make_another_plans_fmu_fit(tmp_path, smsu, capsys):
    """paper-tmtu-high's controller FMU with paper-smsu's <Plan> pasted in: refused (exit 2)."""
    _, theirs = _export(tmp_path, "paper-tmtu-high")
    plan, ours = smsu
    ours_fmu = Path(ours["out"]) / ours["fmus"]["fmi2"]
    with zipfile.ZipFile(ours_fmu) as zf:
        pasted = re.search(r"<Plan [^>]*/>", zf.read("modelDescription.xml").decode()).group(0)
    source = Path(theirs["out"]) / theirs["fmus"]["fmi2"]
    forged = _described(
        source, tmp_path / "forged-fmi2.fmu", lambda xml: re.sub(rb"<Plan [^>]*/>", pasted.encode(), xml)
    )
    code, err, rrd = _run(capsys, tmp_path, forged, "--plant", "discrete")
    assert code == 2 and "its instantiation token is not this plan's" in err
    assert not rrd.exists()
    code, err, _ = _run(capsys, tmp_path, ours_fmu, "--plant", "discrete")  # the real one runs
    assert code == 0, err


def test_a_command_that_is_not_0_or_1_is_exit_3_naming_u(tmp_path, smsu, capsys):
    """The description edited so that u reads the tail cost (a Real): the run stops at the
    first step whose u is not 0/1 (16, the update), exit 3, naming u and the controller FMU; what ran is kept."""
    plan, summary = smsu
    fmu = Path(summary["out"]) / summary["fmus"]["fmi2"]
    u_as_tail_cost = rb'(<ScalarVariable name="u" valueReference=")\d+(".*?>\s*)<Boolean/>'
    edited = _described(
        fmu, tmp_path / "u-real-fmi2.fmu", lambda xml: re.sub(u_as_tail_cost, rb"\g<1>6\g<2><Real/>", xml)
    )
    code, err, rrd = _run(capsys, tmp_path, edited, "--plant", "discrete")
    assert code == 3, err
    # the tail cost is 0 (a valid command) until the update at 16 sets it
    assert "the controller FMU failed at step 16" in err
    assert "u-real-fmi2.fmu: its output u = " in err and "is not a command (0 or 1)" in err
    assert "Traceback" not in err and rrd.exists()


def test_a_controller_fmu_that_aborts_is_named_not_the_plant(tmp_path, smsu, capsys):
    """abort() inside the controller FMU's step 3, the plant the built-in FMU (both in the
    loop's child process): exit 3, the controller FMU and SIGABRT named, at step 3."""
    fmu = _rebuilt(tmp_path, smsu, "if (d->base.k == 3) abort();\n    ", "memcpy(&d->cur, &d->base")
    code, err, rrd = _run(capsys, tmp_path, fmu)
    assert code == 3, err
    assert "the controller FMU failed at step 3" in err and "bad_controller-fmi2.fmu" in err and "SIGABRT" in err
    assert "PiezoLeg" not in err.split("error:", 1)[1]
    assert rrd.exists()


def test_a_controller_fmu_that_hangs_is_named_not_the_plant(tmp_path, smsu, capsys):
    """An endless loop in the controller FMU's step 2: stopped by [plant] step_timeout, exit 3,
    the controller FMU named."""
    fmu = _rebuilt(tmp_path, smsu, "if (d->base.k == 2) for (;;) {}\n    ", "memcpy(&d->cur, &d->base")
    scenario = tmp_path / "s.toml"
    scenario.write_text('[scenario]\nextends = "paper-smsu"\n[plant]\nstep_timeout = 2.0\n')
    rrd = tmp_path / "run.rrd"
    code = main(["run", str(scenario), "--controller", str(fmu), "--rrd", str(rrd)])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "the controller FMU failed at step 2" in err and "bad_controller-fmi2.fmu" in err
    assert "step_timeout" in err


def test_controller_with_lut_is_refused(tmp_path, smsu, capsys):
    _, summary = smsu
    fmu = Path(summary["out"]) / summary["fmus"]["fmi3"]
    code, err, rrd = _run(capsys, tmp_path, fmu, "--lut", str(tmp_path / "t.json"))
    assert code == 2 and "--controller with --lut" in err
    assert not rrd.exists()
