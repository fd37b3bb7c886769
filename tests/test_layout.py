"""The layout the README describes: one namespace, imports that point one way, functions that fit on a screen."""

from __future__ import annotations

import ast
import importlib.metadata
import sys
from pathlib import Path

import pytest

import onoff_cosim.controller

ROOT = Path(onoff_cosim.controller.__file__).resolve().parents[1]
PACKAGES = ("controller", "orchestrator", "plant_fmu", "models")


def _modules(package: str):
    return sorted((ROOT / package).rglob("*.py"))


def _imported(path: Path) -> set[str]:
    """The onoff_cosim packages a module imports (absolute or relative, from any depth)."""
    here = path.relative_to(ROOT).parent.parts  # the module's package, e.g. ("orchestrator", "sim")
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = here[: len(here) - (node.level - 1)]
            target = (*base, *(node.module.split(".") if node.module else ()))
            found.add(target[0] if target else "onoff_cosim")
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("onoff_cosim."):
            found.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            found.update(a.name.split(".")[1] for a in node.names if a.name.startswith("onoff_cosim."))
    return found


def _installed_distribution():
    """The installed onoff-cosim (not an egg-info a build left in the checkout, which may be on sys.path)."""
    paths = [p for p in sys.path if p and Path(p).resolve() != ROOT]
    found = importlib.metadata.distributions(name="onoff-cosim", path=paths)
    return next(iter(found))


def test_one_namespace_in_site_packages():
    dist = _installed_distribution()
    top = {Path(str(f)).parts[0] for f in dist.files or ()}
    # besides the metadata, the console script (in ../bin) and an editable install's finder
    ours = {t for t in top if not t.endswith((".dist-info", ".pth")) and not t.startswith(("__editable__", ".."))}
    assert ours <= {"onoff_cosim", "__pycache__"}, ours
    for name in PACKAGES:
        assert importlib.util.find_spec(f"onoff_cosim.{name}") is not None


def test_the_orchestrator_is_split_by_role():
    """Every orchestrator module lives in a role subpackage, but the shared errors, notes and JSON."""
    flat = {p.name for p in (ROOT / "orchestrator").glob("*.py")}
    assert flat == {"__init__.py", "__main__.py", "errors.py", "jsonout.py", "notes.py"}
    roles = {p.parent.name for p in (ROOT / "orchestrator").glob("*/__init__.py")}
    assert roles == {"config", "sim", "campaign", "record", "paper", "cli", "export"}


def test_a_relative_import_resolves_to_its_package(tmp_path):
    """The import rule's own reading: ``..errors`` two levels up from orchestrator/sim is orchestrator."""
    assert _imported(ROOT / "orchestrator" / "sim" / "master.py") >= {"orchestrator", "controller", "plant_fmu"}


@pytest.mark.parametrize(
    ("package", "forbidden"),
    [("controller", {"orchestrator", "plant_fmu"}), ("plant_fmu", {"controller", "orchestrator"})],
)
def test_imports_point_one_way(package, forbidden):
    for path in _modules(package):
        assert not (_imported(path) & forbidden), f"{path.name} imports {_imported(path) & forbidden}"


def test_no_orchestrator_module_names_a_builtin_plant():
    for path in _modules("orchestrator"):
        assert "PiezoLeg" not in path.read_text(), path.name


def _code_lines(node: ast.FunctionDef, lines: list[str]) -> int:
    """The lines of a function that hold code: not its docstring, blank lines or comment lines
    (so that a function is not packed, or its docstring cut, to fit the rule)."""
    skip = set()
    body = node.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        if isinstance(body[0].value.value, str):
            skip.update(range(body[0].lineno, body[0].end_lineno + 1))
    count = 0
    for number in range(node.lineno, node.end_lineno + 1):
        text = lines[number - 1].strip()
        if number not in skip and text and not text.startswith("#"):
            count += 1
    return count


def test_code_lines_count_code_only():
    """The rule's own reading: a docstring, a comment and a blank line are not counted."""
    source = 'def f(x):\n    """Doc.\n\n    More doc.\n    """\n    # a comment\n\n    y = x\n    return y\n'
    node = ast.parse(source).body[0]
    assert _code_lines(node, source.splitlines()) == 3


def test_functions_fit_on_a_screen():
    """No function over 60 lines of code, but one that says why in its docstring."""
    long = []
    for package in PACKAGES:
        for path in _modules(package):
            text = path.read_text()
            lines = text.splitlines()
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and _code_lines(node, lines) > 60:
                    doc = ast.get_docstring(node) or ""
                    if "over 60 lines, on purpose" not in doc:
                        long.append(f"{path.relative_to(ROOT)}:{node.name} ({_code_lines(node, lines)} code lines)")
    assert not long


def test_nothing_cites_a_file_outside_the_repository():
    """Docstrings, reports and scenario files cite what ships: docs/paper-readings.md, not ../shared."""
    cited = []
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*"):
            if path.suffix in (".py", ".toml", ".md", ".json") and (
                "shared/" in path.read_text() or "DESIGN.md" in path.read_text()
            ):
                cited.append(str(path.relative_to(ROOT)))
    assert not cited


def test_every_module_imports():
    """Each module compiles and imports, including those only the slow tests reach."""
    import importlib

    for package in ("controller", "orchestrator", "plant_fmu"):
        for path in _modules(package):
            if path.name == "__main__.py":
                continue
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(("onoff_cosim", *(parts[:-1] if parts[-1] == "__init__" else parts)))
            importlib.import_module(name)


def test_every_flag_the_readme_names_exists():
    """Every ``--flag`` in the README and the docs site's pages is an option of some
    onoff-cosim command (or of a benchmark script), but the pages' own tools
    (pip's, pytest's, mkdocs'): a renamed or dropped option cannot stay documented."""
    import argparse
    import re

    from onoff_cosim.orchestrator.cli.main import build_parser

    options: set[str] = set()

    def walk(parser: argparse.ArgumentParser) -> None:
        for action in parser._actions:
            options.update(action.option_strings)
            if isinstance(action, argparse._SubParsersAction):
                for sub in action.choices.values():
                    walk(sub)

    walk(build_parser())
    bench = [  # the benchmark scripts' own options
        flag
        for script in sorted((ROOT / "bench").glob("*.py"))
        for flag in re.findall(r'add_argument\(\s*"(--[a-z][a-z0-9-]*)"', script.read_text())
    ]
    texts = [(ROOT / "README.md").read_text(), *(p.read_text() for p in sorted((ROOT / "docs").glob("*.md")))]
    named = {flag for text in texts for flag in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", text)}
    tools = {"--strict", "--site-dir", "--dist", "--durations"}  # mkdocs' and pytest's, named beside ours
    assert len(named) > 45 and not named - options - set(bench) - tools, sorted(named - options - set(bench) - tools)
