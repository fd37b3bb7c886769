"""Data shipped with onoff-cosim: scenario files and the sources of extra plant FMUs."""

__all__ = ["BUILTIN_SCENARIOS"]

#: The scenarios shipped in ``scenarios/``, by name: the paper's and the second plant's. Named
#: here, beside the files, in a module that imports nothing (the command line's parser lists
#: them without loading the loader).
BUILTIN_SCENARIOS = (
    "paper-full-state",
    "paper-smsu",
    "paper-smsu-fine",
    "paper-tmsu",
    "paper-tmsu-high",
    "paper-tmtu-high",
    "rc-leg",
)
