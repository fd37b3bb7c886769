"""Shared fixtures: the paper's case study (golden data), a seeded generator, the FMUs built once,
the command line run in this process (``cli``) and commands started in a process group (``started``)."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

_PAPER = json.loads((Path(__file__).parent / "data" / "paper_section_v.json").read_text())


@pytest.fixture(scope="session")
def paper():
    """The Section V numbers of ``data/paper_section_v.json`` (A, B as arrays, Ts, ...)."""
    return SimpleNamespace(**{k: np.array(v) if isinstance(v, list) else v for k, v in _PAPER.items()})


def _paper_model(**changes):
    """The Section V leg joint with the readings of docs/paper-readings.md (case SMSU)."""
    from onoff_cosim.controller.model import DesignModel

    keys = ("A", "B", "C", "Q", "R", "P0", "N", "xd", "W", "levels", "Ts")
    base = {k: _PAPER[k] for k in keys}
    base["levels"] = tuple(base["levels"])
    base.update(changes)
    return DesignModel(**base)


@pytest.fixture(scope="session")
def paper_model():
    """A factory: the paper's design model with some fields changed, ``paper_model(N=16)``."""
    return _paper_model


@pytest.fixture(scope="session", autouse=True)
def _fmu_cache(tmp_path_factory):
    """Build FMUs into a fresh cache, so the tests exercise the build itself (numba's kernels excepted)."""
    from onoff_cosim.controller._jit import cache_folder

    mp = pytest.MonkeyPatch()
    cache = tmp_path_factory.mktemp("fmu-cache")
    # numba's compiled kernels stay in the user's cache (a command run by a test would
    # otherwise compile them all again in a fresh folder)
    shared = cache_folder()
    shared.mkdir(parents=True, exist_ok=True)
    (cache / "numba").symlink_to(shared, target_is_directory=True)
    mp.setenv("ONOFF_COSIM_CACHE", str(cache))
    yield
    mp.undo()


@pytest.fixture(scope="session")
def piezoleg_fmu(_fmu_cache):
    from onoff_cosim.plant_fmu import builtin_fmu

    return builtin_fmu("PiezoLeg")


@pytest.fixture
def rng():
    """A generator with a fixed seed, fresh for every test."""
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def leg():
    return _paper_model()


@pytest.fixture(scope="session")
def leg_high():
    return _paper_model(Q=_PAPER["Q_high"])


@pytest.fixture
def cli(capsys):
    """``code, out, err = cli("run", "--json", path)``: ``onoff-cosim`` with these arguments
    (each made a string) through its own ``main`` in this process: the exit status and what
    it printed on stdout and stderr since the last call (``capsys``)."""
    from onoff_cosim.orchestrator.cli.main import main

    def run(*argv) -> tuple[int, str, str]:
        code = main([str(a) for a in argv])
        out = capsys.readouterr()
        return code, out.out, out.err

    return run


@pytest.fixture
def room_in_kw(tmp_path):
    """The test room (tests/fmus/Room) as an FMU whose heater declares the unit kW, which no
    <UnitDefinitions> declares: FMPy's check refuses its modelDescription.xml (as a Simulink
    export's Enumeration input was), FMPy's simulation runs it unchecked."""
    import zipfile

    from onoff_cosim.plant_fmu import ensure_built

    room = Path(__file__).resolve().parent / "fmus" / "Room"
    out = tmp_path / "RoomUnchecked.fmu"
    with zipfile.ZipFile(ensure_built(room)) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(
                    b'<Real start="0" min="0" max="2"/>', b'<Real start="0" min="0" max="2" unit="kW"/>'
                )
            dst.writestr(item, data)
    return out


@pytest.fixture
def started():
    """``with started(cmd, **pipes) as proc``: the command in a session of its own, killed with
    its whole group afterwards whatever happened (no process a test starts outlives it)."""
    import contextlib
    import os
    import signal
    import subprocess

    @contextlib.contextmanager
    def start(cmd: list[str], **pipes):
        proc = subprocess.Popen(cmd, start_new_session=True, **pipes)
        try:
            yield proc
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            for pipe in (proc.stdin, proc.stdout, proc.stderr):
                if pipe is not None:
                    pipe.close()

    return start
