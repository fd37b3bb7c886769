"""What the user reads is what the tool does (issue 22): the scenario key reference, the
README's sample output and every command line in the README's code blocks."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from onoff_cosim.orchestrator.cli.main import main
from onoff_cosim.orchestrator.config import reference
from onoff_cosim.orchestrator.config.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_the_key_reference_is_generated_from_the_loader():
    """docs/scenario.md is what the generator writes now, and every key has its meaning."""
    assert (ROOT / "docs" / "scenario.md").read_text() == reference.markdown(), (
        "regenerate: python -m onoff_cosim.orchestrator.config.reference > docs/scenario.md"
    )
    keys = reference.accepted_keys()
    assert {t: set(k) for t, k in keys.items()} == {t: set(m) for t, m in reference.MEANING.items()}


@pytest.mark.parametrize("table", list(reference.accepted_keys()))
def test_the_reference_lists_the_keys_the_loader_accepts(tmp_path, table):
    """The loader's own refusal of an unknown key lists what it allows: the reference's keys."""
    path = tmp_path / "s.toml"
    body = "" if table == "scenario" else f"[{table}]\n"
    path.write_text(f'[scenario]\nextends = "paper-smsu"\n{body}no_such_key = 1\n')
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    allowed = re.search(r"unknown key \(allowed: ([^)]*)\)", str(err.value))
    assert allowed, str(err.value)
    subtables = {"map"} if table == "plant" else set()  # documented as tables of their own
    assert set(allowed.group(1).split(", ")) - subtables == set(reference.accepted_keys()[table])


def _sample_block() -> list[str]:
    section = README.split("## What `onoff-cosim run` shows", 1)[1]
    block = []
    for line in section.splitlines()[1:]:
        if line.startswith("    "):
            block.append(line[4:])
        elif block:
            break
    return block


def test_the_readme_sample_output_is_what_run_prints(tmp_path, monkeypatch, capsys):
    """The README's sample lacked two lines `run` prints; now it is compared line by line."""
    monkeypatch.chdir(tmp_path)
    assert main(["run"]) == 0
    assert capsys.readouterr().out.splitlines() == _sample_block()


def readme_commands() -> list[str]:
    """The `onoff-cosim ...` lines of the README's indented code blocks, comments cut."""
    found = []
    for line in README.splitlines():
        if line.startswith("    onoff-cosim "):
            found.append(re.split(r"\s{2,}#", line.strip())[0].strip())
    return found


#: Commands that cannot run here, and why (each is tested elsewhere).
_CANNOT = {
    "--dask tcp://scheduler:8786": "names a cluster this machine does not have (test_hardening starts one)",
    "reproduce": "takes about 6 minutes (the slow test_reproduce runs it small)",
}
#: Small sample counts, so that the whole README runs in a few minutes.
_SMALL = {"montecarlo": "60", "bruteforce": "100", "lut": "100", "energy": "100"}


def _runnable(command: str) -> list[str] | None:
    if any(marker in command for marker in _CANNOT):
        return None
    argv = shlex.split(command)[1:]
    small = _SMALL.get(argv[0])
    if small is not None:
        if "--samples" in argv:
            argv[argv.index("--samples") + 1] = small
        else:
            argv += ["--samples", small]
    if argv[0] == "energy":
        argv += ["--max-measurements", "2"]
    return argv


def test_the_readme_names_commands():
    """The README's command lines name every command of the parser, most of them runnable here."""
    from onoff_cosim.orchestrator.cli.main import build_parser

    commands = readme_commands()
    assert len(commands) >= 15 and sum(_runnable(c) is not None for c in commands) >= 13
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert {shlex.split(c)[1] for c in commands} == set(sub.choices)


@pytest.mark.slow
def test_every_readme_command_runs(tmp_path):
    """Every command line of the README, in its order, in a fresh folder (the user's own
    `my-stage.toml` extends the three-state rc-leg, a plant of its own), exits 0."""
    (tmp_path / "my-stage.toml").write_text('[scenario]\nextends = "rc-leg"\n')
    ran = []
    for command in ["onoff-cosim run", *readme_commands()]:  # the set-up command's run first
        argv = _runnable(command)
        if argv is None:
            continue
        proc = subprocess.run(
            [sys.executable, "-m", "onoff_cosim.orchestrator", *argv], cwd=tmp_path, capture_output=True, text=True
        )
        assert proc.returncode == 0, f"{command}\n{proc.stderr[-2000:]}"
        ran.append(command)
    assert len(ran) == 1 + sum(_runnable(c) is not None for c in readme_commands())
