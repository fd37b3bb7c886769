"""Lookup tables that lie are refused (issue 29, item 2): a table edited after ``lut`` wrote
it (its digest), and one whose tails do not fit the plan's updates even with the digest made
to match, by ``run`` and ``export-controller`` alike, exit 2 with no traceback."""

from __future__ import annotations

import json

import pytest

from onoff_cosim.orchestrator.cli.main import main
from onoff_cosim.orchestrator.config.lutfile import table_digest


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    """paper-smsu's one-measurement table (update at 16: tails of 25 - 16 = 9 bits) and
    paper-tmtu-high's plan tables (updates at 17 and 23: 8 and 2 bits)."""
    folder = tmp_path_factory.mktemp("lut")
    assert main(["lut", "paper-smsu", "--out", str(folder / "smsu.json")]) == 0
    assert main(["lut", "paper-tmtu-high", "--out", str(folder / "tmtu.json")]) == 0
    smsu, tmtu = (json.loads((folder / f).read_text()) for f in ("smsu.json", "tmtu.json"))
    assert {len(s) for s in smsu["sequences"]} == {9}
    assert [{len(s) for s in t["sequences"]} for t in tmtu["tables"]] == [{8}, {2}]
    return {"paper-smsu": smsu, "paper-tmtu-high": tmtu}


def _short_tails(doc):
    """Every stored tail two bits short (7 for the 9-input tail; 6 and 0 in the plan tables)."""
    if doc.get("kind") == "plan":
        for t in doc["tables"]:
            t["sequences"] = [s[:-2] for s in t["sequences"]]
    else:
        doc["sequences"] = [s[:-2] for s in doc["sequences"]]


def _write(tmp_path, doc, edit, *, digest: bool):
    doc = json.loads(json.dumps(doc))
    edit(doc)
    if digest:
        doc.pop("digest")
        doc["digest"] = table_digest(doc)
    path = tmp_path / "table.json"
    path.write_text(json.dumps(doc))
    return str(path)


def _command(command, scenario, path, tmp_path):
    if command == "run":
        return ["run", scenario, "--plant", "discrete", "--lut", path, "--rrd", str(tmp_path / "r.rrd")]
    return ["export-controller", scenario, "--lut", path, "--out", str(tmp_path / "ctl"), "--no-fmu"]


@pytest.mark.parametrize("command", ["run", "export-controller"])
@pytest.mark.parametrize("scenario", ["paper-smsu", "paper-tmtu-high"])
def test_tails_that_do_not_fit_the_update_are_refused(tmp_path, capsys, tables, scenario, command):
    path = _write(tmp_path, tables[scenario], _short_tails, digest=True)
    code = main(_command(command, scenario, path, tmp_path))
    err = capsys.readouterr().err
    assert code == 2, err
    assert f"--lut {path}" in err and "needs at least one tail of" in err and "Traceback" not in err
    assert not (tmp_path / "ctl").exists() and not (tmp_path / "r.rrd").exists()


@pytest.mark.parametrize("command", ["run", "export-controller"])
def test_an_edited_table_is_refused_by_its_digest(tmp_path, capsys, tables, command):
    def flip(doc):
        doc["sequences"][0][0] = 1 - doc["sequences"][0][0]

    path = _write(tmp_path, tables["paper-smsu"], flip, digest=False)
    code = main(_command(command, "paper-smsu", path, tmp_path))
    err = capsys.readouterr().err
    assert code == 2 and "changed after onoff-cosim lut wrote it" in err


def test_the_tables_as_written_run(tmp_path, capsys, tables):
    path = _write(tmp_path, tables["paper-tmtu-high"], lambda d: None, digest=False)
    assert main(_command("run", "paper-tmtu-high", path, tmp_path)) == 0, capsys.readouterr().err
