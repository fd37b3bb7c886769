"""FMUs that ship sources and unpacked FMU folders (issue 31, item 4): an FMU with no binary for
this platform but its sources is built on first use (FMPy's CMake project, from the description's
<SourceFiles>) and cached; a build that fails names the compiler's first error; an unpacked FMU
folder is taken as the FMU; any other folder is told what is expected. The FMU is the test room
(tests/fmus/Room) written as a source FMU, whose exact step is known (Van Loan)."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

ROOM = Path(__file__).resolve().parents[1] / "fmus" / "Room"
AC = np.array([[-1 / 600, 1 / 600], [1 / 1800, -1 / 1800 - 1 / 3600]])
BC = np.array([[0.01, 0.0], [0.0, 1 / 3600]])
PHI = expm(np.block([[AC, BC], [np.zeros((2, 4))]]) * 60.0)[:2, :2]
BARE = ["--Ts", "60", "--levels", "0,1", "--command", "heater", "--state", "T_air,T_wall", "--json"]


@pytest.fixture(scope="module")
def source_fmu(tmp_path_factory):
    """The room as a tool that ships sources exports it: description and sources/, no binary."""
    from onoff_cosim.plant_fmu import write_source_fmu

    path = write_source_fmu(ROOM, tmp_path_factory.mktemp("src") / "RoomSources.fmu")
    with zipfile.ZipFile(path) as zf:
        assert not any(n.startswith("binaries/") for n in zf.namelist())
    return path


def _unpacked(fmu: Path, folder: Path) -> Path:
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(folder)
    return folder


def test_an_fmu_that_ships_only_sources_is_built_once_and_identified(source_fmu, cli):
    from onoff_cosim.plant_fmu import cache_dir

    code, out, err = cli("identify", str(source_fmu), *BARE)
    assert code == 0, err
    assert "RoomSources.fmu has no binary for linux64: building its sources" in err
    np.testing.assert_allclose(json.loads(out)["A"], PHI, rtol=1e-9)
    built = sorted((cache_dir() / "built").glob("RoomSources-*.fmu"))
    assert len(built) == 1
    code, again, err = cli("identify", str(source_fmu), *BARE)
    assert code == 0 and "building" not in err and json.loads(again)["A"] == json.loads(out)["A"]


def test_an_unpacked_fmu_folder_is_the_fmu(source_fmu, tmp_path, cli):
    """The folder of the FMU built above (its binary in it): packed, not built again."""
    from onoff_cosim.plant_fmu import cache_dir, platform_fmu

    folder = _unpacked(platform_fmu(source_fmu, max_bytes=1 << 30), tmp_path / "Room")
    code, out, err = cli("identify", str(folder), *BARE)
    assert code == 0 and "building" not in err, err
    np.testing.assert_allclose(json.loads(out)["A"], PHI, rtol=1e-9)
    assert sorted((cache_dir() / "packed").glob("Room-*.fmu"))


def test_a_failed_build_names_the_compilers_first_error(source_fmu, tmp_path, cli):
    from onoff_cosim.plant_fmu import cache_dir

    folder = _unpacked(source_fmu, tmp_path / "Broken")
    glue = folder / "sources" / "fmi2.c"  # the first file compiled
    lines = glue.read_text().count("\n")
    glue.write_text(glue.read_text() + "#error this model is broken\n")
    code, _, err = cli("identify", str(folder), *BARE)
    assert code == 2, err
    assert f"{folder}: no binary for this platform" in err and "it has no binaries at all" in err
    said = next(line for line in err.splitlines() if line.startswith("onoff-cosim: error:"))
    assert said.endswith(
        f"but building them failed at `cmake --build ...`: sources/fmi2.c:{lines + 1}:2: error: "
        "#error this model is broken"
    ), said
    assert not list((cache_dir() / "built").glob("Broken-*"))


def test_fmi1_sources_cannot_be_built(tmp_path, cli):
    from onoff_cosim.plant_fmu import write_source_fmu

    fmu = write_source_fmu(ROOM, tmp_path / "Room1.fmu", fmi_version=1)
    code, _, err = cli("identify", str(fmu), *BARE)
    assert code == 2 and "FMI 1.0 cannot list them: build it with the tool that exported it" in err, err


def test_a_folder_that_is_no_fmu_is_told_what_is_expected(tmp_path, cli):
    (tmp_path / "notes.txt").write_text("not an FMU")
    code, _, err = cli("identify", str(tmp_path), *BARE)
    assert code == 2, err
    assert "is a folder, but neither an unpacked FMU (modelDescription.xml at its top" in err
    assert (tmp_path / "notes.txt").read_text() == "not an FMU"


@pytest.mark.slow
def test_an_fmi3_fmu_that_ships_only_sources_is_built_from_its_build_description(tmp_path):
    """The built-in leg as an FMI 3.0 source FMU (sources/buildDescription.xml): built into FMI
    3.0's platform folder, and FMPy's validation finds nothing wrong with the result."""
    from fmpy.validation import validate_fmu

    from onoff_cosim.plant_fmu import builtin_source_dir, platform_fmu, write_source_fmu

    fmu = write_source_fmu(builtin_source_dir("PiezoLeg"), tmp_path / "Leg3.fmu", fmi_version=3)
    built = platform_fmu(fmu, max_bytes=1 << 30)
    with zipfile.ZipFile(built) as zf:
        assert "binaries/x86_64-linux/PiezoLeg.so" in zf.namelist()
    assert validate_fmu(str(built)) == []
