"""The plant as an FMU: C sources of the FMI models, their build, and a loader that steps any FMU."""

from .build import (
    BUILTIN_MODELS,
    FMUBuildError,
    build_fmu,
    builtin_source_dir,
    cache_dir,
    ensure_built,
    is_fmu_source_dir,
    piezoleg_parameters,
)
from .fmu import (
    CoSimulationFMU,
    FMUError,
    FMUInfo,
    FMUStepError,
    FMUVariable,
    VariableRole,
    check_variables,
    inspect_fmu,
)

__all__ = [
    "BUILTIN_MODELS",
    "CoSimulationFMU",
    "FMUBuildError",
    "FMUError",
    "FMUInfo",
    "FMUStepError",
    "FMUVariable",
    "VariableRole",
    "build_fmu",
    "builtin_fmu",
    "builtin_source_dir",
    "cache_dir",
    "check_variables",
    "ensure_built",
    "inspect_fmu",
    "is_fmu_source_dir",
    "piezoleg_parameters",
]


def builtin_fmu(name: str = "PiezoLeg", *, fmi_version: int = 2):
    """Path of the built-in FMU *name* (FMI 2.0 or 3.0), built into the cache on first use."""
    return ensure_built(builtin_source_dir(name), fmi_version=fmi_version)
