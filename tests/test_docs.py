"""The documentation site: it builds with ``mkdocs build --strict``, the README links to its
pages, and the pages that show commands or code (the own-plant tutorial, the Python API's
worked example) show what those commands and that code do."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

CHECKOUT = Path(__file__).resolve().parents[1]
DOCS = CHECKOUT / "docs"

needs_checkout = pytest.mark.skipif(not (CHECKOUT / "mkdocs.yml").is_file(), reason="needs the source checkout")


def _fenced(text: str) -> list[tuple[str, str]]:
    """The fenced code blocks of a page, in order: (language, body)."""
    return [(m.group(1), m.group(2)) for m in re.finditer(r"^```(\w*)\n(.*?)^```\s*$", text, re.M | re.S)]


@needs_checkout
def test_the_docs_site_builds_strict(tmp_path):
    """Every page in the navigation, every link and anchor between pages resolves (strict: a
    warning fails the build), and every page in docs/ is in the navigation."""
    pytest.importorskip("mkdocs")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mkdocs",
            "build",
            "--strict",
            "--config-file",
            str(CHECKOUT / "mkdocs.yml"),
            "--site-dir",
            str(tmp_path / "site"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert 'not included in the "nav"' not in proc.stderr, proc.stderr
    pages = {p.stem for p in DOCS.glob("*.md")}
    built = {p.parent.name for p in (tmp_path / "site").glob("*/index.html")} | {"index"}
    assert pages <= built, pages - built


@needs_checkout
def test_the_readme_links_to_pages_that_exist():
    """Each relative link of the README names a file of the checkout, and the README reaches
    every page of the site; links into docs/ also resolve their #anchor to a heading."""
    readme = (CHECKOUT / "README.md").read_text()
    links = re.findall(r"\]\(([^)\s]+)\)", readme)
    local = [link for link in links if not re.match(r"[a-z]+://", link)]
    assert len(local) >= 10
    for link in local:
        path, _, anchor = link.partition("#")
        assert (CHECKOUT / path).exists(), link
        if anchor:
            headings = re.findall(r"^#+ (.+)$", (CHECKOUT / path).read_text(), re.M)
            slugs = {re.sub(r"[^\w\- ]", "", h).strip().lower().replace(" ", "-") for h in headings}
            assert anchor in slugs, (link, sorted(slugs))
    pages = {f"docs/{p.name}" for p in DOCS.glob("*.md")} - {"docs/index.md"}
    assert pages <= {link.partition("#")[0] for link in local}, pages - set(local)


def test_the_readme_is_a_manual():
    """At most 250 lines, and no project history."""
    readme = (CHECKOUT / "README.md").read_text()
    assert len(readme.splitlines()) <= 250
    for word in ("issue", "earlier version", "the issue asked", "was measured before"):
        assert word not in readme.lower(), word


# The room of tests/fmus/Room (its model.c): inputs [heater + draft, T_out], Ts = 60 s.
_AC = np.array([[-1 / 600, 1 / 600], [1 / 1800, -1 / 1800 - 1 / 3600]])
_BC = np.array([[0.01, 0.0], [0.0, 1 / 3600]])


def _room_zoh(Ts: float = 60.0, T_out: float = 16.0):
    """The exact discrete (A, B, d) of the room (Van Loan's block exponential), d from T_out."""
    M = expm(np.block([[_AC, _BC], [np.zeros((2, 4))]]) * Ts)
    return M[:2, :2], M[:2, 2], T_out * M[:2, 3]


def _model_numbers(text: str) -> dict[str, np.ndarray]:
    found = {}
    for key in ("A", "B", "offset"):
        m = re.search(rf"^{key} = (.+)$", text, re.M)
        found[key] = np.array(eval(m.group(1)))  # a TOML array of numbers is a Python literal
    return found


def _without_times(text: str) -> list[str]:
    """Lines with the wall times a command reports masked, e.g. ``(0.023 s)``."""
    return [re.sub(r"\(\d+(\.\d+)? s\)", "(T s)", line.rstrip()) for line in text.strip().splitlines()]


@pytest.mark.slow  # builds the room's FMU, plans it and runs 201 closed loops, in fresh processes (20 s)
@needs_checkout
def test_the_own_plant_tutorial_runs_as_written(tmp_path):
    """The ``sh`` blocks of docs/own-plant.md, in order, in one shell in an empty folder with
    tests/fmus/Room beside it: identify fits the room's exact zero-order hold (to 1e-8), the
    plan and the run print what the page shows, the air ends within 0.2 C of 21 C, and the
    campaign's closed loop is near the reduced objective and far below the open loop."""
    page = (DOCS / "own-plant.md").read_text()
    blocks = _fenced(page)
    shells = [body for lang, body in blocks if lang == "sh"]
    assert len(shells) == 5
    shown = {i: body for i, (lang, body) in enumerate(blocks) if lang == "text"}
    shutil.copytree(CHECKOUT / "tests" / "fmus" / "Room", tmp_path / "tests" / "fmus" / "Room")
    script = "".join(f"echo '@@ block {i}'\n{body}" for i, body in enumerate(shells))
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    proc = subprocess.run(
        ["bash", "-euo", "pipefail", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = dict(re.findall(r"^@@ block (\d+)\n(.*?)(?=^@@ block |\Z)", proc.stdout, re.M | re.S))

    A, B, d = _room_zoh()
    fitted = _model_numbers((tmp_path / "room.toml").read_text())
    model_shown = _model_numbers(next(t for t in shown.values() if "[model]" in t))
    for got in (fitted, model_shown):
        np.testing.assert_allclose(got["A"], A, rtol=1e-8)
        np.testing.assert_allclose(got["B"], B, rtol=1e-8)
        np.testing.assert_allclose(got["offset"], d, rtol=1e-6)

    schedule_shown = next(t for t in shown.values() if t.startswith("scenario          room"))
    assert _without_times(out["3"]) == _without_times(schedule_shown)
    run_shown = next(t for t in shown.values() if t.startswith("final state"))
    run_lines = out["4"].splitlines()
    assert run_lines[: len(run_shown.strip().splitlines())] == run_shown.strip().splitlines()
    T_air = float(re.search(r"final state\s+T_air = ([\d.]+)", out["4"]).group(1))
    assert abs(T_air - 21.0) < 0.2
    closed = re.search(r"^closed loop\s+([\d.e+-]+) \+- ([\d.e+-]+)", out["4"], re.M)
    opened = re.search(r"^open loop\s+([\d.e+-]+) \+- ([\d.e+-]+)", out["4"], re.M)
    reduced = float(re.search(r"reduced cost\s+([\d.e+-]+)", out["3"]).group(1))
    mean, se = float(closed.group(1)), float(closed.group(2))
    assert abs(mean - reduced) < 4 * se and float(opened.group(1)) > 5 * mean
    assert (tmp_path / "runs" / "room-0.rrd").is_file()


@needs_checkout  # plans paper-smsu twice and runs 400 design-model closed loops (about 3 s)
def test_the_python_api_example_runs_as_written(tmp_path, monkeypatch, capsys):
    """The ``python`` block of docs/python-api.md prints what the page shows (seed 0, so the
    same numbers), and what it shows is right: the plan of Table I's SMSU row (16, 406.0), the
    open loop's trace(W P_N) of 694.7, and a campaign mean within two standard errors of the
    predicted cost."""
    page = (DOCS / "python-api.md").read_text()
    blocks = _fenced(page)
    (code,) = [body for lang, body in blocks if lang == "python"]
    shown = next(body for lang, body in blocks if lang == "text")
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "docs/python-api.md", "exec"), {"__name__": "docs_example"})
    printed = capsys.readouterr().out
    assert printed.strip().splitlines() == shown.strip().splitlines()
    values = dict(re.findall(r"^(closed loop|predicted) ([\d.]+)", printed, re.M))
    se = float(re.search(r"\+- ([\d.]+)", printed).group(1))
    assert abs(float(values["closed loop"]) - float(values["predicted"])) < 2 * se
    assert "measure at (16,)" in printed and "406.0" in printed and "694.7" in printed


def test_getting_started_shows_the_output_the_readme_holds_to_run():
    """The first run's output on docs/getting-started.md is the README's sample, which
    tests/test_readme.py compares line by line with what ``run`` prints."""
    readme = (CHECKOUT / "README.md").read_text()
    sample = readme.split("## What `onoff-cosim run` shows", 1)[1].split("\n\n", 2)[1]
    assert sample.startswith("    final state") and sample in (DOCS / "getting-started.md").read_text()
