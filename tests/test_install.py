"""The install: the README's two set-up commands, in order, in one fresh venv; no cache in the install tree."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

import onoff_cosim.controller
from onoff_cosim.controller._jit import cache_folder

PACKAGE = Path(onoff_cosim.controller.__file__).resolve().parent.parent  # what the import system loads
CHECKOUT = Path(__file__).resolve().parents[1]


def _cache_files(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if p.suffix in (".nbi", ".nbc")]


@pytest.mark.slow  # a fresh interpreter compiles the kernels into an empty cache (10 s)
def test_compiled_kernels_are_cached_in_the_user_cache_not_the_install_tree(tmp_path):
    """A command compiles (or loads) the kernels in the cache folder it is given, and the
    package it runs from holds no numba cache file afterwards."""
    env = {**os.environ, "ONOFF_COSIM_CACHE": str(tmp_path)}
    # this test's own folder: the kernels compile afresh there (tails only, a few seconds)
    code = (
        "import numpy as np\n"
        "from onoff_cosim.controller.tails import solve_tail\n"
        "from onoff_cosim.orchestrator.config import load_scenario\n"
        "m = load_scenario('paper-smsu').model\n"
        "print(solve_tail(m, np.zeros(2), 16).cost)\n"
    )
    subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, timeout=300)
    ours = _cache_files(tmp_path / "numba")
    assert any(p.name.startswith("_tail_exact.") for p in ours), sorted(p.name for p in ours)
    assert _cache_files(PACKAGE) == []


def test_cache_folder_follows_the_fmu_cache(monkeypatch, tmp_path):
    from onoff_cosim.plant_fmu.build import cache_dir

    monkeypatch.setenv("ONOFF_COSIM_CACHE", str(tmp_path / "c"))
    assert cache_folder() == cache_dir() / "numba" == tmp_path / "c" / "numba"
    monkeypatch.delenv("ONOFF_COSIM_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_folder() == cache_dir() / "numba" == tmp_path / "xdg" / "onoff-cosim" / "numba"


def _setup_commands() -> list[str]:
    """The README's set-up commands, in the order it gives them."""
    text = (CHECKOUT / "README.md").read_text()
    section = text.split("## Set-up", 1)[1].split("\n## ", 1)[0]
    return [m.group(1).strip() for m in re.finditer(r"^    (pip install .+)$", section, re.M)]


def test_the_readme_has_two_setup_commands():
    commands = _setup_commands()
    assert commands == ["pip install . && onoff-cosim run", 'pip install -e ".[test]" && python -m pytest']


@pytest.mark.slow
def test_the_readme_setup_commands_work_in_order_in_one_fresh_venv(tmp_path):
    """``pip install . && onoff-cosim run``, then ``pip install -e ".[test]" && python -m pytest``
    in the same venv, on a copy of the checkout with fresh caches. The test command runs
    as written up to collection plus this package's layout tests (the whole suite is CI's
    job); a folder left in site-packages by the first install would shadow the editable
    package and stop it at collection."""
    if not (CHECKOUT / "pyproject.toml").is_file():
        pytest.skip("needs the source checkout")
    src = tmp_path / "src"
    ignore = shutil.ignore_patterns(".git", "build", "*.egg-info", "__pycache__", "runs", ".pytest_cache")
    shutil.copytree(CHECKOUT, src, ignore=ignore)
    venv.EnvBuilder(with_pip=True).create(tmp_path / "venv")
    bin_dir = tmp_path / "venv" / "bin"
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    env.update(PATH=f"{bin_dir}{os.pathsep}{env['PATH']}", ONOFF_COSIM_CACHE=str(tmp_path / "cache"))
    first, second = _setup_commands()

    def sh(command: str) -> subprocess.CompletedProcess:
        return subprocess.run(["bash", "-c", command], cwd=src, env=env, capture_output=True, text=True, timeout=1800)

    ran = sh(first)
    assert ran.returncode == 0, ran.stderr[-3000:]
    assert "recording" in ran.stdout
    site = next((tmp_path / "venv" / "lib").glob("python3*/site-packages"))
    assert _cache_files(site) == []
    tested = sh(second + " --collect-only -q -p no:cacheprovider && python -m pytest -q tests/test_layout.py")
    assert tested.returncode == 0, (tested.stdout + tested.stderr)[-3000:]
    assert re.search(r"\d+ passed", tested.stdout)
