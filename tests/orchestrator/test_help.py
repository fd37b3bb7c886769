"""``onoff-cosim --help`` and ``onoff-cosim COMMAND --help`` load none of the heavy parts:
numba (most of the start-up), CasADi and FMPy are imported where a command uses them."""

from __future__ import annotations

import json
import subprocess
import sys

from onoff_cosim.orchestrator.cli.main import build_parser

HEAVY = ("numba", "casadi", "fmpy")

#: In a fresh interpreter: the command's own ``main`` on each ``--help`` given (one JSON list
#: of arguments), its exit status and usage, then the heavy modules the interpreter holds.
_PROBE = f"""
import contextlib, io, json, sys
from onoff_cosim.orchestrator.cli.main import main
seen = []
for argv in json.loads(sys.argv[1]):
    out, status = io.StringIO(), None
    with contextlib.redirect_stdout(out):
        try:
            main(argv)
        except SystemExit as exc:
            status = exc.code
    seen.append([argv, status, out.getvalue()[:40], [m for m in {HEAVY!r} if m in sys.modules]])
print(json.dumps(seen))
"""


def _commands() -> list[str]:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return sorted(sub.choices)


def test_help_imports_no_numba_casadi_or_fmpy():
    commands = _commands()
    assert {"run", "schedule", "montecarlo", "export-controller", "identify"} <= set(commands)
    asked = [["--help"], *([c, "--help"] for c in commands)]
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(asked)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    seen = json.loads(proc.stdout)
    assert [argv for argv, *_ in seen] == asked
    for argv, status, usage, loaded in seen:
        assert status == 0 and usage.startswith("usage: onoff-cosim"), (argv, status, usage)
        assert loaded == [], f"onoff-cosim {' '.join(argv)} imported {loaded}"


def test_a_command_still_loads_what_it_needs(capsys):
    """The lazy dispatch runs the command itself: a bad scenario name is still exit 2 with the
    loader's own message (the input errors are looked up after the command's imports)."""
    from onoff_cosim.orchestrator.cli.main import main

    assert main(["schedule", "no-such-scenario"]) == 2
    assert "no built-in scenario of that name" in capsys.readouterr().err
