"""The ``onoff-cosim`` command line: the parser and ``main``, the commands, the text they print."""

from . import exiting  # noqa: F401 (first: a Ctrl-C while the rest imports is exit 130, not a traceback)
from .main import build_parser, main

__all__ = ["build_parser", "main"]
