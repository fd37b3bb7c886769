"""The export folder (issue 29, item 1): a re-export replaces only the files the earlier one
wrote, keeps the user's, refuses edited ones and foreign folders, and a killed export leaves
nothing behind that the next one does not sweep."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from onoff_cosim.orchestrator.cli.main import main
from onoff_cosim.orchestrator.config.plans import scenario_plan
from onoff_cosim.orchestrator.config.scenario import load_scenario
from onoff_cosim.orchestrator.errors import UserError
from onoff_cosim.orchestrator.export.controller import ControllerPlan
from onoff_cosim.orchestrator.export.package import KIND, MANIFEST, export_controller


@pytest.fixture(scope="module")
def smsu():
    scenario = load_scenario("paper-smsu")
    p = scenario_plan(scenario, cache=False)
    return scenario, ControllerPlan(scenario.model, p.open_loop.bits, p.measurement_times, p.updates.times)


def _export(out, smsu, **kwargs):
    scenario, plan = smsu
    return export_controller(out, scenario.name, plan, about={"scenario": scenario.name}, fmus=False, **kwargs)


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_re_export_keeps_the_users_files_and_records_what_it_wrote(tmp_path, smsu, capsys):
    out = tmp_path / "ctl"
    first = _export(out, smsu)
    (out / "main.c").write_text("int main(void) { return 0; }\n")
    (out / "board").mkdir()
    (out / "board" / "notes.txt").write_text("pins\n")
    _export(out, smsu)
    assert (out / "main.c").read_text() == "int main(void) { return 0; }\n"
    assert (out / "board" / "notes.txt").read_text() == "pins\n"
    err = capsys.readouterr().err
    assert "kept your files" in err and "board, main.c" in err
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["kind"] == KIND and manifest["complete"] is True
    generated = manifest["generated"]
    assert set(generated) == set(first["files"]) - {MANIFEST}  # the user's files are not listed
    for name, sha in generated.items():
        assert _sha(out / name) == sha, name


def test_an_edited_generated_file_is_refused_unless_forced(tmp_path, smsu):
    out = tmp_path / "ctl"
    _export(out, smsu)
    edited = out / "onoff_config.h"
    edited.write_text(edited.read_text() + "/* my change */\n")
    with pytest.raises(UserError, match="onoff_config.h changed since the export wrote it"):
        _export(out, smsu)
    assert edited.read_text().endswith("/* my change */\n")  # left as the user made it
    _export(out, smsu, force=True)
    assert "my change" not in edited.read_text()


def test_a_folder_with_another_tools_export_json_is_foreign(tmp_path, smsu):
    """A project folder with another tool's export.json is refused whole (exit 2), untouched."""
    out = tmp_path / "project"
    (out / "src").mkdir(parents=True)
    files = {"export.json": '{"name": "my-web-app"}\n', "README.md": "# app\n", "src/app.py": "print(1)\n"}
    for name, text in files.items():
        (out / name).write_text(text)
    code = main(["export-controller", "paper-smsu", "--out", str(out), "--no-fmu"])
    assert code == 2
    assert {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()} == set(files)
    assert all((out / n).read_text() == t for n, t in files.items())


def test_a_users_file_the_export_would_overwrite_is_refused(tmp_path, smsu):
    """A file of the user's under a name the export now writes (another scenario's name, say)."""
    out = tmp_path / "ctl"
    _export(out, smsu)
    (out / "paper_smsu_plan.c").unlink()
    manifest = json.loads((out / MANIFEST).read_text())
    del manifest["generated"]["paper_smsu_plan.c"]
    (out / MANIFEST).write_text(json.dumps(manifest))
    (out / "paper_smsu_plan.c").write_text("/* mine */\n")
    with pytest.raises(UserError, match="would overwrite paper_smsu_plan.c"):
        _export(out, smsu)
    assert (out / "paper_smsu_plan.c").read_text() == "/* mine */\n"


def test_files_the_new_export_no_longer_writes_are_removed(tmp_path, smsu):
    """An earlier export's generated file that this one does not write (unedited) goes."""
    out = tmp_path / "ctl"
    _export(out, smsu)
    manifest = json.loads((out / MANIFEST).read_text())
    (out / "old_plan.c").write_text("/* generated */\n")
    manifest["generated"]["old_plan.c"] = _sha(out / "old_plan.c")
    (out / MANIFEST).write_text(json.dumps(manifest))
    _export(out, smsu)
    assert not (out / "old_plan.c").exists()


def test_out_dot_inside_an_export(tmp_path, smsu, monkeypatch):
    out = tmp_path / "ctl"
    _export(out, smsu)
    monkeypatch.chdir(out)
    assert main(["export-controller", "paper-smsu", "--out", ".", "--no-fmu"]) == 0
    assert json.loads((out / MANIFEST).read_text())["complete"] is True


def _staging(out: Path) -> list[Path]:
    return [p for p in out.iterdir() if "onoff-export-staging" in p.name] if out.is_dir() else []


def test_a_killed_export_is_swept_by_the_next(tmp_path, smsu):
    """SIGKILL while the export compiles (its staging folder exists, locked): the next export
    removes the staging folder and the build folders of the killed process."""
    out = tmp_path / "ctl"
    env = {**os.environ, "TMPDIR": str(tmp_path / "tmp")}
    (tmp_path / "tmp").mkdir()
    command = [sys.executable, "-m", "onoff_cosim.orchestrator", "export-controller", "paper-smsu", "--out", str(out)]
    proc = subprocess.Popen(command, env=env, start_new_session=True, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300  # only a bound on a hung test: the export reaches this in seconds
        while not any((tmp_path / "tmp").glob("onoff-ctrl-fmu-*")) and time.monotonic() < deadline:
            assert proc.poll() is None, "the export ended before it built its FMUs"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert _staging(out), "the killed export left no staging folder (nothing to sweep: the test proves nothing)"
    assert not (out / MANIFEST).exists()  # nothing looks complete
    old = {p.name for p in (tmp_path / "tmp").iterdir()}
    assert any(n.startswith("onoff-ctrl-fmu-") for n in old)
    done = subprocess.run(command[:-2] + ["--out", str(out), "--no-fmu"], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert not _staging(out)
    left = {p.name for p in (tmp_path / "tmp").iterdir()} & old
    assert not [n for n in left if n.startswith(("onoff-ctrl-fmu-", "onoff-fmubuild-", "onoff-export-"))], left
    assert json.loads((out / MANIFEST).read_text())["complete"] is True
