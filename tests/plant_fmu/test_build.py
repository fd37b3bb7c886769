"""Building FMUs from C sources: caching, validation, and the errors a user meets."""

from __future__ import annotations

import shutil
import zipfile

import pytest

from onoff_cosim.plant_fmu import FMUBuildError, build_fmu, builtin_source_dir, ensure_built
from onoff_cosim.plant_fmu import build as build_module


def test_build_writes_a_complete_fmu(tmp_path):
    out = build_fmu(builtin_source_dir("PiezoLeg"), tmp_path / "sub" / "leg.fmu")
    names = zipfile.ZipFile(out).namelist()
    assert "modelDescription.xml" in names
    assert any(n.startswith("binaries/") and n.endswith("PiezoLeg.so") for n in names)
    assert "sources/model.c" in names and "sources/fmi2.c" in names
    assert [p.name for p in out.parent.iterdir()] == ["leg.fmu"]  # no partial files left


def test_cache_reuses_and_rebuilds_on_source_change(tmp_path, monkeypatch):
    monkeypatch.setenv("ONOFF_COSIM_CACHE", str(tmp_path / "cache"))
    src = tmp_path / "PiezoLeg"
    shutil.copytree(builtin_source_dir("PiezoLeg"), src)
    first = ensure_built(src)
    assert ensure_built(src) == first
    (src / "model.c").write_text((src / "model.c").read_text() + "\n/* edited */\n")
    second = ensure_built(src)
    assert second != first and second.is_file()


def test_unknown_builtin_names_the_choices():
    with pytest.raises(FMUBuildError, match="unknown built-in FMU 'Nope'.*PiezoLeg"):
        builtin_source_dir("Nope")


def test_not_a_source_folder(tmp_path):
    with pytest.raises(FMUBuildError, match="not an FMU source folder.*config.h"):
        build_fmu(tmp_path, tmp_path / "x.fmu")


def test_compile_error_reports_output_and_leaves_nothing(tmp_path):
    src = tmp_path / "PiezoLeg"
    shutil.copytree(builtin_source_dir("PiezoLeg"), src)
    (src / "model.c").write_text("this is not C;\n")
    out = tmp_path / "out" / "broken.fmu"
    with pytest.raises(FMUBuildError, match="building PiezoLeg failed"):
        build_fmu(src, out)
    assert not out.exists()
    assert not out.parent.exists() or not any(out.parent.iterdir())


def test_missing_cmake_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setattr(build_module.shutil, "which", lambda name: None)
    with pytest.raises(FMUBuildError, match="CMake was not found.*pip install cmake"):
        build_fmu(builtin_source_dir("PiezoLeg"), tmp_path / "x.fmu")


def test_missing_compiler_says_what_to_install(tmp_path, monkeypatch):
    real_which = shutil.which
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(build_module.shutil, "which", lambda name: real_which(name) if name == "cmake" else None)
    with pytest.raises(FMUBuildError, match="No C compiler was found.*apt-get install gcc"):
        build_fmu(builtin_source_dir("PiezoLeg"), tmp_path / "x.fmu")
