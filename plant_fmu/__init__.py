"""The plant as an FMU: C sources of the FMI models, their build, and a loader that steps any FMU."""

from .build import (
    DEFAULT_MODEL,
    FMUBuildError,
    build_description,
    build_fmu,
    builtin_models,
    builtin_source_dir,
    cache_dir,
    ensure_built,
    is_fmu_source_dir,
    is_unpacked_fmu,
    pack_fmu_folder,
    platform_fmu,
    write_source_fmu,
)
from .files import (
    LockBusy,
    atomic_path,
    atomic_paths,
    atomic_write,
    exclusive_lock,
    lock_name,
    locked_folder,
    open_lock,
    sweep_locked,
)
from .fmu import (
    INTERFACES,
    MAX_UNPACKED,
    CoSimulationFMU,
    FMUError,
    FMUInfo,
    FMUInstance,
    FMUStepError,
    FMUVariable,
    VariableRole,
    check_unpacked_size,
    check_variables,
    clear_unpacked,
    inspect_fmu,
    release_unpacked,
    sweep_unpacked,
    unpack_fmu,
    validation_problems,
)
from .modelexchange import DEFAULT_TOLERANCE, ModelExchangeFMU
from .modelfolder import MAP_KEYS, DesignParameters, PlantData, PlantDataError, continuous_model

__all__ = [
    "DEFAULT_MODEL",
    "DEFAULT_TOLERANCE",
    "INTERFACES",
    "MAP_KEYS",
    "CoSimulationFMU",
    "DesignParameters",
    "FMUBuildError",
    "FMUError",
    "FMUInfo",
    "FMUInstance",
    "FMUStepError",
    "FMUVariable",
    "LockBusy",
    "ModelExchangeFMU",
    "PlantData",
    "PlantDataError",
    "VariableRole",
    "atomic_path",
    "atomic_paths",
    "atomic_write",
    "exclusive_lock",
    "lock_name",
    "locked_folder",
    "open_lock",
    "build_description",
    "build_fmu",
    "builtin_fmu",
    "builtin_models",
    "builtin_source_dir",
    "cache_dir",
    "check_variables",
    "continuous_model",
    "ensure_built",
    "inspect_fmu",
    "is_fmu_source_dir",
    "is_unpacked_fmu",
    "pack_fmu_folder",
    "platform_fmu",
    "write_source_fmu",
    "MAX_UNPACKED",
    "check_unpacked_size",
    "clear_unpacked",
    "release_unpacked",
    "sweep_locked",
    "sweep_unpacked",
    "unpack_fmu",
    "validation_problems",
    "open_fmu",
]


def builtin_fmu(name: str = DEFAULT_MODEL, *, fmi_version: int = 2):
    """Path of the built-in FMU *name* (FMI 1.0, 2.0 or 3.0 where its folder describes it), built on first use."""
    return ensure_built(builtin_source_dir(name), fmi_version=fmi_version)


def open_fmu(info, *, interface: str = "auto", tolerance: float | None = None, **kwargs) -> FMUInstance:
    """An instance of the FMU through the interface ``[plant] interface`` asks for:
    co-simulation where the FMU has it (``auto``), else model exchange integrated by CVode
    at the relative ``tolerance`` (see :mod:`.modelexchange`)."""
    info = info if isinstance(info, FMUInfo) else inspect_fmu(info)
    if info.interface(interface) == "model-exchange":
        return ModelExchangeFMU(info, tolerance=tolerance, **kwargs)
    return CoSimulationFMU(info, **kwargs)
