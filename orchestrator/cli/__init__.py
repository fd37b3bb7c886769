"""The ``onoff-cosim`` command line: the parser and ``main``, the commands, the text they print."""

from .main import build_parser, main

__all__ = ["build_parser", "main"]
