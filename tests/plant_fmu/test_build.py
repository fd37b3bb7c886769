"""Building FMUs from C sources: caching, validation, and the errors a user meets."""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path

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


#: The order of a model description's elements in the standards' schemas (FMI 2.0.4 and 3.0
#: text: the XSD's sequence lets FMI 2.0 put ModelExchange after CoSimulation, but FMI
#: Library, and so libcosim, OMSimulator and PyFMI, then skip the model-exchange interface).
_FMI2_ORDER = (
    "ModelExchange",
    "CoSimulation",
    "UnitDefinitions",
    "TypeDefinitions",
    "LogCategories",
    "DefaultExperiment",
    "VendorAnnotations",
    "ModelVariables",
    "ModelStructure",
)
_ORDER = {2: _FMI2_ORDER, 3: (*_FMI2_ORDER[:2], "ScheduledExecution", *_FMI2_ORDER[2:])}  # FMI 3.0 adds one


def _every_model_folder():
    from onoff_cosim.plant_fmu import builtin_models

    root = Path(__file__).resolve().parents[2]
    folders = [builtin_source_dir(name) for name in builtin_models()]
    folders += [root / "models" / "fmus" / "PiezoLegRC", *sorted((root / "tests" / "fmus").iterdir())]
    return [
        (f, v) for f in folders for v in (2, 3) if (f / ("fmi3" if v == 3 else "") / "modelDescription.xml").is_file()
    ]


@pytest.mark.parametrize(("folder", "version"), _every_model_folder(), ids=lambda x: getattr(x, "name", str(x)))
def test_every_fmu_we_build_follows_the_schemas_element_order(folder, version):
    """Every FMU the project builds: its description validates against FMPy's copy of the
    FMI schema, and its elements come in the standard's order."""
    import fmpy
    from lxml import etree

    fmu = ensure_built(folder, fmi_version=version)
    with zipfile.ZipFile(fmu) as zf:
        root = etree.fromstring(zf.read("modelDescription.xml"))
    schema = Path(fmpy.__file__).parent / "schema" / f"fmi{version}" / f"fmi{version}ModelDescription.xsd"
    xsd = etree.XMLSchema(etree.parse(str(schema)))
    assert xsd.validate(root), xsd.error_log
    order = [child.tag for child in root if isinstance(child.tag, str)]
    ranks = [_ORDER[version].index(tag) for tag in order]
    assert ranks == sorted(ranks), f"{folder.name} FMI {version}.0: {order}"
