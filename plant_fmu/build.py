"""Build FMUs from the C sources in ``plant_fmu/csrc`` (or a user's folder), and a tool's FMU from its sources."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

from .files import atomic_path, atomic_write, file_sha256, locked_folder

__all__ = [
    "DEFAULT_MODEL",
    "FMUBuildError",
    "build_description",
    "build_fmu",
    "builtin_models",
    "builtin_source_dir",
    "cache_dir",
    "ensure_built",
    "is_fmu_source_dir",
    "is_unpacked_fmu",
    "model_identifier",
    "pack_fmu_folder",
    "platform_fmu",
    "run_cmake",
    "write_source_fmu",
]

#: The temporary build folders of :func:`build_fmu` (swept by their lock if a build is killed).
BUILD_PREFIX = "onoff-fmubuild-"

_CSRC = Path(__file__).resolve().parent / "csrc"
_COMMON = _CSRC / "common"
MODEL_FILES = ("config.h", "model.c", "modelDescription.xml")

#: The built-in plant a scenario gets when its ``[plant]`` names none.
DEFAULT_MODEL = "PiezoLeg"


class FMUBuildError(RuntimeError):
    """The FMU could not be built; the message says what to install or fix."""


def is_fmu_source_dir(path: Path) -> bool:
    """True if *path* is a model folder: ``config.h``, ``model.c`` and ``modelDescription.xml``."""
    return path.is_dir() and all((path / f).is_file() for f in MODEL_FILES)


def builtin_models() -> tuple[str, ...]:
    """The models whose sources ship in ``plant_fmu/csrc`` (every model folder there), by name."""
    return tuple(sorted(p.name for p in _CSRC.iterdir() if is_fmu_source_dir(p)))


def builtin_source_dir(name: str) -> Path:
    """Source folder of a built-in model (``builtin:NAME``)."""
    models = builtin_models()
    if name not in models:
        raise FMUBuildError(f"unknown built-in FMU {name!r}; the built-in models are {', '.join(models)}")
    return _CSRC / name


def model_identifier(source_dir: Path) -> str:
    """The ``MODEL_IDENTIFIER`` that the folder's ``config.h`` defines."""
    import re

    text = (source_dir / "config.h").read_text(encoding="utf-8", errors="replace")
    found = re.search(r"^\s*#\s*define\s+MODEL_IDENTIFIER\s+(\w+)", text, re.M)
    if not found:
        raise FMUBuildError(f"{source_dir / 'config.h'}: no `#define MODEL_IDENTIFIER <name>`")
    return found.group(1)


def build_description(source_dir: Path, fmi_version: int) -> str:
    """The FMI build description (``sources/buildDescription.xml``) of a model folder.

    Written from the folder, not kept by hand per FMI version: the shared glue for the
    version (``fmi2.c`` or ``fmi3.c``), ``instance.c`` and ``lti.c``, then the model's
    own C files; the model identifier comes from ``config.h``. (For FMI 2.0 the same list
    also goes into the description's ``<SourceFiles>``.)
    """
    files = "\n".join(f'      <SourceFile name="{name}"/>' for name in _source_file_names(source_dir, fmi_version))
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<fmiBuildDescription fmiVersion="3.0">\n'
        f'  <BuildConfiguration modelIdentifier="{model_identifier(source_dir)}">\n'
        '    <SourceFileSet language="C99">\n'
        f"{files}\n"
        "    </SourceFileSet>\n"
        "  </BuildConfiguration>\n"
        "</fmiBuildDescription>\n"
    )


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


def _model_description(source_dir: Path, fmi_version: int) -> Path:
    """The model description of a model folder for FMI 2.0 (top level), 3.0 (``fmi3/``) or 1.0
    (``fmi1/``: co-simulation where it has ``<Implementation>``, else model exchange)."""
    if fmi_version not in (1, 2, 3):
        raise FMUBuildError(f"fmi_version must be 1, 2 or 3, got {fmi_version!r}")
    md = (source_dir if fmi_version == 2 else source_dir / f"fmi{fmi_version}") / "modelDescription.xml"
    if not md.is_file():
        missing = md.relative_to(source_dir)
        raise FMUBuildError(f"{source_dir}: no FMI {fmi_version}.0 description ({missing} missing)")
    return md


def _source_files(source_dir: Path) -> list[Path]:
    """The C sources and notes of a model folder and of the shared glue (descriptions apart)."""
    model = sorted(p for p in source_dir.iterdir() if p.is_file() and p.suffix in {".c", ".h", ".md"})
    common = sorted(p for p in _COMMON.iterdir() if p.is_file())
    return model + common


def _source_hash(source_dir: Path, fmi_version: int) -> str:
    digest = hashlib.sha256()
    for path in _source_files(source_dir) + [_model_description(source_dir, fmi_version)]:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    digest.update(build_description(source_dir, fmi_version).encode())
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


def _source_file_names(source_dir: Path, fmi_version: int) -> list[str]:
    """The C files of a build: the glue for the FMI version, then the model's own."""
    own = sorted(p.name for p in source_dir.iterdir() if p.is_file() and p.suffix == ".c")
    return [f"fmi{fmi_version}.c", "instance.c", "lti.c"] + own


def _fmi2_description(source_dir: Path) -> bytes:
    """The FMI 2.0 model description with its ``<SourceFiles>`` written from the folder.

    FMI 2.0 lists a source FMU's files in the description itself (FMPy builds from that
    list; FMI 3.0 uses ``buildDescription.xml``), so the list is generated here rather
    than kept by hand in each model's description.
    """
    from lxml import etree

    path = _model_description(source_dir, 2)
    try:
        tree = etree.parse(str(path))
    except etree.XMLSyntaxError as exc:
        raise FMUBuildError(f"{path}: not valid XML ({exc})") from None
    root = tree.getroot()
    if root.find("CoSimulation") is None:
        raise FMUBuildError(f"{path}: no <CoSimulation> element (onoff-cosim builds co-simulation FMUs)")
    for interface in ("CoSimulation", "ModelExchange"):  # each interface lists the sources
        element = root.find(interface)
        if element is None:
            continue
        for old in element.findall("SourceFiles"):
            element.remove(old)
        files = etree.Element("SourceFiles")
        for name in _source_file_names(source_dir, 2):
            etree.SubElement(files, "File", name=name)
        element.insert(0, files)
    return etree.tostring(tree, xml_declaration=True, encoding="UTF-8")


def _layout_source_fmu(source_dir: Path, unzipdir: Path, fmi_version: int) -> None:
    """Lay a model folder out as a source FMU: description, sources, generated build description, readme."""
    sources = unzipdir / "sources"
    sources.mkdir(parents=True)
    if fmi_version == 2:
        (unzipdir / "modelDescription.xml").write_bytes(_fmi2_description(source_dir))
    else:
        shutil.copy2(_model_description(source_dir, fmi_version), unzipdir / "modelDescription.xml")
    if fmi_version > 1:  # FMI 1.0 has no way to list an FMU's sources
        (sources / "buildDescription.xml").write_text(build_description(source_dir, fmi_version), encoding="utf-8")
    for path in _source_files(source_dir):
        shutil.copy2(path, sources / path.name)
    if (source_dir / "readme.md").is_file():
        (unzipdir / "documentation").mkdir()
        shutil.copy2(source_dir / "readme.md", unzipdir / "documentation" / "readme.md")


def _fmi1_cmake_settings(source_dir: Path, unzipdir: Path, build_dir: Path, options: dict) -> None:
    """FMPy's CMake cache for an FMI 1.0 model folder, written here: FMPy's own
    (``create_cmake_settings``) reads the sources from a build description FMI 1.0 does not
    have, and installs into FMI 3.0's platform folder, not FMI 1.0's ``binaries/linux64``."""
    import fmpy

    sources = unzipdir / "sources"
    files = ";".join((sources / name).as_posix() for name in _source_file_names(source_dir, 1))
    lines = [
        "CMAKE_BUILD_TYPE:STRING=Release",
        f"FMI_MODEL_IDENTIFIER:STRING={model_identifier(source_dir)}",
        f"FMI_INCLUDE_DIRS:STRING={sources.as_posix()}",
        f"FMI_SOURCES:STRING={files}",
        "FMI_DEFINITIONS:STRING=",
        f"FMI_TARGET_DIR:STRING={(unzipdir / 'binaries' / fmpy.platform).as_posix()}",
        "FMI_ALL_WARNINGS:BOOL=OFF",
        *(f"{name}={value}" for name, value in options.items()),
    ]
    (build_dir / "CMakeCache.txt").write_text("\n".join(lines) + "\n")


def _compile(source_dir: Path, unzipdir: Path, build_dir: Path, fmi_version: int = 2) -> None:
    """Configure and build with FMPy's CMake project; the binaries are installed into *unzipdir*."""
    from fmpy.build import create_cmake_settings

    _, compiler = _check_toolchain()
    options = {"CMAKE_C_COMPILER:FILEPATH": compiler, "CMAKE_C_FLAGS:STRING": "-fvisibility=hidden -O2"}
    if fmi_version == 1:
        _fmi1_cmake_settings(source_dir, unzipdir, build_dir, options)
    else:
        try:
            create_cmake_settings(unzipdir, build_dir, configuration="Release", cmake_options=options)
        except Exception as exc:  # FMPy raises plain exceptions for descriptions it cannot read
            raise FMUBuildError(f"{source_dir}: FMPy cannot read the model's build settings ({exc})") from None
    run_cmake(build_dir, source_dir.name)


def run_cmake(build_dir: Path, what: str) -> None:
    """Configure and build FMPy's CMake project (``fmpy/c-code``) from the cache in *build_dir*,
    installing the binary where the cache says. A failure is an :class:`FMUBuildError` that
    names the compiler's first error line, with the end of the output below it."""
    import fmpy

    cmake, _ = _check_toolchain()
    source = Path(fmpy.__file__).parent / "c-code"
    for command in (
        [cmake, "-S", str(source), "-B", str(build_dir)],
        [cmake, "--build", str(build_dir), "--target", "install", "--config", "Release"],
    ):
        proc = subprocess.run(command, capture_output=True, text=True)
        if proc.returncode != 0:
            output = proc.stdout + proc.stderr
            first = _first_error(output)
            tail = "\n".join(output.strip().splitlines()[-15:])
            raise FMUBuildError(
                f"building {what} failed at `{Path(command[0]).name} {command[1]} ...`"
                + (f": {first}" if first else "")
                + "\n"
                + tail
            )


def _first_error(output: str) -> str | None:
    """The compiler's (or linker's, or CMake's) first error line in a build's output."""
    import re

    for line in output.splitlines():
        if re.search(r"\berror\b", line, re.I) and not line.lstrip().startswith(("make", "gmake", "ninja")):
            return line.strip()
    return None


def build_fmu(source_dir: str | os.PathLike, out: str | os.PathLike, *, fmi_version: int = 2) -> Path:
    """Compile a model folder into a co-simulation FMU at *out* and validate it.

    The folder holds ``config.h``, ``model.c`` and ``modelDescription.xml`` (FMI 2.0),
    and optionally ``fmi3/modelDescription.xml`` for ``fmi_version=3`` (``fmi1/`` for FMI 1.0,
    whose one binary exports co-simulation and, where the model has it, model exchange); the shared FMI
    glue of ``plant_fmu/csrc/common`` (``fmi1.c``, ``fmi2.c`` or ``fmi3.c``) is added and the build
    description is written from the folder. The sources are laid out as a source FMU
    and compiled with FMPy's build support (CMake settings from ``buildDescription.xml``),
    with ``-fvisibility=hidden`` so only the FMI functions are exported. The .fmu is
    written to a temporary name and moved into place only once it is complete and
    ``fmpy.validation.validate_fmu`` reports no problem.
    """
    from fmpy.validation import validate_fmu

    source_dir = Path(source_dir)
    if not is_fmu_source_dir(source_dir):
        missing = [f for f in MODEL_FILES if not (source_dir / f).is_file()]
        raise FMUBuildError(f"{source_dir}: not an FMU source folder (missing {', '.join(missing)})")
    _model_description(source_dir, fmi_version)
    _check_toolchain()
    with locked_folder(BUILD_PREFIX) as tmp:  # swept if this process is killed
        unzipdir, build_dir = Path(tmp) / "fmu", Path(tmp) / "build"
        _layout_source_fmu(source_dir, unzipdir, fmi_version)
        build_dir.mkdir()
        _compile(source_dir, unzipdir, build_dir, fmi_version)
        with atomic_path(out) as partial:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
                for path in sorted(unzipdir.rglob("*")):
                    if path.is_file():
                        zf.write(path, path.relative_to(unzipdir).as_posix())
            problems = validate_fmu(str(partial))
            if problems:
                raise FMUBuildError(f"the FMU built from {source_dir} does not validate:\n- " + "\n- ".join(problems))
    return Path(out)


def write_source_fmu(source_dir: str | os.PathLike, out: str | os.PathLike, *, fmi_version: int = 2) -> Path:
    """A model folder as a source FMU at *out*: its description, ``sources/`` (with the build
    description) and no binary, as a tool that ships sources exports it; a plant builds it for
    its platform on first use (:func:`platform_fmu`)."""
    source_dir = Path(source_dir)
    if not is_fmu_source_dir(source_dir):
        raise FMUBuildError(f"{source_dir}: not an FMU source folder")
    with locked_folder(BUILD_PREFIX) as tmp:
        unzipdir = Path(tmp) / "fmu"
        _layout_source_fmu(source_dir, unzipdir, fmi_version)
        with atomic_path(out) as partial:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
                for path in sorted(unzipdir.rglob("*")):
                    if path.is_file():
                        zf.write(path, path.relative_to(unzipdir).as_posix())
    return Path(out)


def ensure_built(source_dir: str | os.PathLike, *, fmi_version: int = 2) -> Path:
    """Return the cached FMU built from *source_dir*, building it on first use.

    The cache key is a hash of the model's and the shared glue's sources, so an
    edit to the C code rebuilds instead of reusing a stale binary; a cached file that
    does not match the sha256 its build recorded (``NAME.fmu.sha256``) is rebuilt too.
    """
    source_dir = Path(source_dir).resolve()
    if not is_fmu_source_dir(source_dir):
        raise FMUBuildError(f"{source_dir}: not an FMU source folder")
    target = cache_dir() / f"{source_dir.name}-fmi{fmi_version}-{_source_hash(source_dir, fmi_version)}.fmu"
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FMUBuildError(
            f"cannot create the FMU cache folder {target.parent} ({exc.strerror or exc}); "
            "set ONOFF_COSIM_CACHE to a folder you can write"
        ) from None
    if not _intact(target):
        build_fmu(source_dir, target, fmi_version=fmi_version)
        atomic_write(_digest_path(target), file_sha256(target))
    return target


def _digest_path(fmu: Path) -> Path:
    return fmu.with_name(fmu.name + ".sha256")


def _intact(fmu: Path) -> bool:
    """Whether the cached FMU is the file its build recorded beside it (its sha256): one that
    was truncated, damaged or replaced since, or has no record, is built again."""
    try:
        return fmu.is_file() and _digest_path(fmu).read_text().strip() == file_sha256(fmu)
    except OSError:
        return False


# -- FMUs that ship sources, and unpacked FMU folders -------------------------------------------


def is_unpacked_fmu(path: Path) -> bool:
    """True if *path* is an FMU unpacked into a folder: ``modelDescription.xml`` at its top
    (and not a model source folder, which has ``config.h`` and ``model.c`` beside it)."""
    return path.is_dir() and (path / "modelDescription.xml").is_file() and not is_fmu_source_dir(path)


def pack_fmu_folder(folder: str | os.PathLike, *, max_bytes: int) -> Path:
    """The unpacked FMU *folder* as an .fmu archive in the cache (``packed/``), keyed by a hash
    of its files' paths and contents, so that an edit packs it again. Regular files only (a
    link is followed where it stays inside the folder); refused beyond *max_bytes*
    (``[plant] max_unpacked``)."""
    folder = Path(folder).resolve()
    files, size = [], 0
    for path in sorted(folder.rglob("*")):
        if path.is_symlink() and not path.resolve().is_relative_to(folder):
            raise FMUBuildError(f"{folder}: {path.relative_to(folder)} links outside the FMU folder")
        if path.is_file():
            files.append(path)
            size += path.stat().st_size
            if size > max_bytes:
                raise FMUBuildError(
                    f"{folder}: the FMU folder holds more than {max_bytes} bytes ([plant] max_unpacked); "
                    "raise it if this FMU is really that large"
                )
    digest = hashlib.sha256()
    for path in files:
        digest.update(path.relative_to(folder).as_posix().encode() + b"\0")
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    target = _cache_folder("packed") / f"{folder.name}-{digest.hexdigest()[:12]}.fmu"
    if not _intact(target):
        with atomic_path(target) as partial:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
                for path in files:
                    zf.write(path, path.relative_to(folder).as_posix())
        atomic_write(_digest_path(target), file_sha256(target))
    return target


def _cache_folder(name: str) -> Path:
    folder = cache_dir() / name
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FMUBuildError(
            f"cannot create the FMU cache folder {folder} ({exc.strerror or exc}); "
            "set ONOFF_COSIM_CACHE to a folder you can write"
        ) from None
    return folder


def _platform_binaries(names: list[str], md) -> tuple[str, list[str]]:
    """This platform's binary folder for the FMU's FMI version, and the model identifiers
    (one per interface) that have a binary there."""
    import fmpy

    platform = fmpy.platform_tuple if md.fmiVersion.startswith("3.") else fmpy.platform
    ids = {i.modelIdentifier for i in (md.coSimulation, md.modelExchange) if i is not None}
    have = [i for i in ids if any(n.startswith(f"binaries/{platform}/{i}.") for n in names)]
    return platform, have


def _binaries_said(names: list[str], platform: str, identifiers) -> str:
    """What the archive's ``binaries/`` folder holds, for a message."""
    files = [n.split("/") for n in names if n.startswith("binaries/") and n.count("/") >= 2 and not n.endswith("/")]
    others = sorted({parts[1] for parts in files})
    if not others:
        return "it has no binaries at all"
    here = sorted({parts[-1] for parts in files if parts[1] == platform})
    if here:
        return f"its {platform} folder holds {', '.join(here)}, not {' or '.join(f'{i}.*' for i in identifiers)}"
    return f"it has binaries for {', '.join(others)}"


def platform_fmu(path: str | os.PathLike, *, max_bytes: int, named: str | os.PathLike | None = None, say=None) -> Path:
    """*path* itself where the FMU has a binary for this platform (or ships no ``sources/``);
    else the FMU with its sources built for this platform, cached (``built/``, keyed by the
    archive's sha256) like the model folders.

    FMPy's build support compiles them with CMake: FMI 2.0 lists the sources in the model
    description's ``<SourceFiles>``, FMI 3.0 in ``sources/buildDescription.xml``. An FMU that
    lists none (FMI 1.0 has no way to), or whose build fails, is an :class:`FMUBuildError`
    naming the compiler's first error line; nothing is left in the cache. ``named``: what the
    user named (an unpacked folder), for messages; ``say``: called with a line when it builds."""
    from fmpy import read_model_description

    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
        md = read_model_description(str(path), validate=False)
    except Exception:  # not an FMU: inspect_fmu says so, naming the file
        return path
    platform, have = _platform_binaries(names, md)
    ids = sorted({i.modelIdentifier for i in (md.coSimulation, md.modelExchange) if i is not None})
    if have or not any(n.startswith("sources/") and not n.endswith("/") for n in names):
        return path
    named = Path(named) if named is not None else path
    where = (
        f"{named}: no binary for this platform ({platform}): {_binaries_said(names, platform, ids)}; it ships sources"
    )
    if md.fmiVersion.startswith("1."):
        raise FMUBuildError(f"{where}, but FMI 1.0 cannot list them: build it with the tool that exported it")
    if not md.buildConfigurations:
        fmi2 = md.fmiVersion.startswith("2.")
        listed = "<SourceFiles> in modelDescription.xml" if fmi2 else "sources/buildDescription.xml"
        raise FMUBuildError(f"{where}, but does not list them ({listed} missing): build it with its tool")
    target = _cache_folder("built") / f"{path.stem}-{file_sha256(path)[:12]}.fmu"
    if not _intact(target):
        _check_toolchain()
        if say is not None:
            say(f"{named.name} has no binary for {platform}: building its sources (once; cached in {target.parent})")
        _build_sources(path, md, target, where=where, platform=platform, max_bytes=max_bytes)
    return target


def _build_sources(path: Path, md, target: Path, *, where: str, platform: str, max_bytes: int) -> None:
    """Unpack the FMU, build its sources with FMPy's CMake project, and write the FMU with its
    new binary to *target* (atomically), with its sha256 beside it."""
    from fmpy.build import create_cmake_settings

    with locked_folder(BUILD_PREFIX) as tmp:  # swept if this process is killed
        unzipdir, build_dir = Path(tmp) / "fmu", Path(tmp) / "build"
        with zipfile.ZipFile(path) as zf:
            members = zf.infolist()
            if sum(m.file_size for m in members) > max_bytes:
                raise FMUBuildError(f"{path}: unpacks to more than {max_bytes} bytes ([plant] max_unpacked)")
            zf.extractall(unzipdir, members)
        build_dir.mkdir()
        try:
            create_cmake_settings(unzipdir, build_dir, configuration="Release")
        except Exception as exc:
            raise FMUBuildError(f"{where}; FMPy cannot read its build settings ({exc})") from None
        try:
            run_cmake(build_dir, "them")
        except FMUBuildError as exc:  # the files named as the archive has them (sources/model.c)
            raise FMUBuildError(f"{where}, but {str(exc).replace(f'{unzipdir}{os.sep}', '')}") from None
        _, have = _platform_binaries([p.relative_to(unzipdir).as_posix() for p in unzipdir.rglob("*")], md)
        if not have:
            raise FMUBuildError(f"{where}; the build ran but left no binaries/{platform}/<model identifier> library")
        with atomic_path(target) as partial:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
                for file in sorted(unzipdir.rglob("*")):
                    if file.is_file():
                        zf.write(file, file.relative_to(unzipdir).as_posix())
    atomic_write(_digest_path(target), file_sha256(target))
