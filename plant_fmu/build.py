"""Build co-simulation FMUs from the C sources in ``plant_fmu/csrc`` (or a user's folder)."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

__all__ = [
    "BUILTIN_MODELS",
    "FMUBuildError",
    "build_fmu",
    "builtin_source_dir",
    "cache_dir",
    "ensure_built",
    "is_fmu_source_dir",
    "piezoleg_parameters",
]

_CSRC = Path(__file__).resolve().parent / "csrc"
_COMMON = _CSRC / "common"
_MODEL_FILES = ("config.h", "model.c", "modelDescription.xml", "buildDescription.xml")

#: Models whose sources ship inside the package, addressed as ``builtin:NAME``.
BUILTIN_MODELS = ("PiezoLeg",)


class FMUBuildError(RuntimeError):
    """The FMU could not be built; the message says what to install or fix."""


def builtin_source_dir(name: str) -> Path:
    """Source folder of a built-in model (``builtin:NAME``)."""
    if name not in BUILTIN_MODELS:
        raise FMUBuildError(f"unknown built-in FMU {name!r}; the built-in models are {', '.join(BUILTIN_MODELS)}")
    return _CSRC / name


def is_fmu_source_dir(path: Path) -> bool:
    """True if *path* is a model folder shaped like ``plant_fmu/csrc/PiezoLeg``."""
    return path.is_dir() and all((path / f).is_file() for f in _MODEL_FILES)


def cache_dir() -> Path:
    """Where built FMUs are kept: ``$ONOFF_COSIM_CACHE`` or ``~/.cache/onoff-cosim``.

    Outside the source tree, so the same location serves ``pip install .`` and
    ``pip install -e .``.
    """
    env = os.environ.get("ONOFF_COSIM_CACHE")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "onoff-cosim"


def _descriptions(source_dir: Path, fmi_version: int) -> tuple[Path, Path]:
    """The model and build descriptions of a model folder for FMI 2.0 (top level) or 3.0 (``fmi3/``)."""
    if fmi_version not in (2, 3):
        raise FMUBuildError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    folder = source_dir if fmi_version == 2 else source_dir / "fmi3"
    md, bd = folder / "modelDescription.xml", folder / "buildDescription.xml"
    missing = [str(p.relative_to(source_dir)) for p in (md, bd) if not p.is_file()]
    if missing:
        raise FMUBuildError(f"{source_dir}: no FMI {fmi_version}.0 description ({', '.join(missing)} missing)")
    return md, bd


def _source_files(source_dir: Path) -> list[Path]:
    """The C sources and notes of a model folder and of the shared glue (descriptions apart)."""
    model = sorted(p for p in source_dir.iterdir() if p.is_file() and p.suffix in {".c", ".h", ".md"})
    common = sorted(p for p in _COMMON.iterdir() if p.is_file())
    return model + common


def _source_hash(source_dir: Path, fmi_version: int) -> str:
    digest = hashlib.sha256()
    for path in _source_files(source_dir) + list(_descriptions(source_dir, fmi_version)):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def _check_toolchain() -> tuple[str, str]:
    cmake = shutil.which("cmake")
    if cmake is None:
        raise FMUBuildError(
            "CMake was not found on PATH; it is needed to build the FMU. "
            "Install it with `pip install cmake` (FMPy depends on it) or `apt-get install cmake`."
        )
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if compiler is None:
        raise FMUBuildError(
            "No C compiler was found (looked for $CC, cc, gcc, clang); it is needed to build "
            "the FMU. Install one, e.g. `apt-get install gcc`."
        )
    return cmake, compiler


def build_fmu(source_dir: str | os.PathLike, out: str | os.PathLike, *, fmi_version: int = 2) -> Path:
    """Compile a model folder into a co-simulation FMU at *out* and validate it.

    The folder holds ``config.h``, ``model.c``, ``modelDescription.xml`` and
    ``buildDescription.xml`` (FMI 2.0), and optionally ``fmi3/modelDescription.xml``
    and ``fmi3/buildDescription.xml`` for ``fmi_version=3``; the shared FMI glue of
    ``plant_fmu/csrc/common`` (``fmi2.c`` or ``fmi3.c``) is added. The sources are
    laid out as a source FMU and compiled with FMPy's build support (CMake settings from ``buildDescription.xml``), with
    ``-fvisibility=hidden`` so only the FMI functions are exported. The .fmu is
    written to a temporary name and moved into place only once it is complete and
    ``fmpy.validation.validate_fmu`` reports no problem.
    """
    from fmpy.build import create_cmake_settings
    from fmpy.validation import validate_fmu

    source_dir = Path(source_dir)
    out = Path(out)
    if not is_fmu_source_dir(source_dir):
        missing = [f for f in _MODEL_FILES if not (source_dir / f).is_file()]
        raise FMUBuildError(f"{source_dir}: not an FMU source folder (missing {', '.join(missing)})")
    md, bd = _descriptions(source_dir, fmi_version)
    cmake, compiler = _check_toolchain()
    import fmpy

    with tempfile.TemporaryDirectory(prefix="onoff-fmu-") as tmp:
        unzipdir = Path(tmp) / "fmu"
        sources = unzipdir / "sources"
        sources.mkdir(parents=True)
        shutil.copy2(md, unzipdir / "modelDescription.xml")
        shutil.copy2(bd, sources / "buildDescription.xml")
        for path in _source_files(source_dir):
            shutil.copy2(path, sources / path.name)
        if (source_dir / "readme.md").is_file():
            (unzipdir / "documentation").mkdir()
            shutil.copy2(source_dir / "readme.md", unzipdir / "documentation" / "readme.md")
        build_dir = Path(tmp) / "build"
        build_dir.mkdir()
        create_cmake_settings(
            unzipdir,
            build_dir,
            configuration="Release",
            cmake_options={
                "CMAKE_C_COMPILER:FILEPATH": compiler,
                "CMAKE_C_FLAGS:STRING": "-fvisibility=hidden -O2",
            },
        )
        source = Path(fmpy.__file__).parent / "c-code"
        for command in (
            [cmake, "-S", str(source), "-B", str(build_dir)],
            [cmake, "--build", str(build_dir), "--target", "install", "--config", "Release"],
        ):
            proc = subprocess.run(command, capture_output=True, text=True)
            if proc.returncode != 0:
                raise FMUBuildError(
                    f"building {source_dir.name} failed at `{' '.join(command[:2])} ...`:\n"
                    + (proc.stdout + proc.stderr)[-4000:]
                )
        out.parent.mkdir(parents=True, exist_ok=True)
        partial = out.with_name(f".{out.name}.{os.getpid()}.partial")
        try:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
                for path in sorted(unzipdir.rglob("*")):
                    if path.is_file():
                        zf.write(path, path.relative_to(unzipdir).as_posix())
            problems = validate_fmu(str(partial))
            if problems:
                raise FMUBuildError(f"the FMU built from {source_dir} does not validate:\n- " + "\n- ".join(problems))
            os.replace(partial, out)
        finally:
            partial.unlink(missing_ok=True)
    return out


def ensure_built(source_dir: str | os.PathLike, *, fmi_version: int = 2) -> Path:
    """Return the cached FMU built from *source_dir*, building it on first use.

    The cache key is a hash of the model's and the shared glue's sources, so an
    edit to the C code rebuilds instead of reusing a stale binary.
    """
    source_dir = Path(source_dir).resolve()
    if not is_fmu_source_dir(source_dir):
        raise FMUBuildError(f"{source_dir}: not an FMU source folder")
    target = cache_dir() / f"{source_dir.name}-fmi{fmi_version}-{_source_hash(source_dir, fmi_version)}.fmu"
    if not target.is_file():
        build_fmu(source_dir, target, fmi_version=fmi_version)
    return target


def piezoleg_parameters(A, B, Ts: float) -> dict[str, float]:
    """PiezoLeg's continuous ``Ac``, ``Bc`` parameters from a discrete (A, B) at Ts.

    The matrix logarithm of the augmented ZOH matrix ``[[A, B], [0, 1]]`` divided by
    Ts is ``[[Ac, Bc], [0, 0]]``; it exists as a real matrix when A has no
    eigenvalue on the closed negative real axis.
    """
    import numpy as np
    from scipy.linalg import logm

    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(-1, 1)
    if A.shape != (2, 2) or B.shape != (2, 1):
        raise ValueError("the built-in PiezoLeg has two states: A must be 2 x 2 and B 2 x 1")
    eig = np.linalg.eigvals(A)
    if np.any((np.abs(eig.imag) < 1e-12) & (eig.real <= 0)):
        raise ValueError(f"A has an eigenvalue on the negative real axis ({eig}); no real continuous model exists")
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2:], M[2, 2] = A, B, 1.0
    L = logm(M) / Ts
    L = np.real_if_close(L, tol=1e6)
    if np.iscomplexobj(L):
        raise ValueError("the matrix logarithm of (A, B) is not real; no continuous model exists")
    return {"Ac11": L[0, 0], "Ac12": L[0, 1], "Ac21": L[1, 0], "Ac22": L[1, 1], "Bc1": L[0, 2], "Bc2": L[1, 2]}
