"""Benchmark: how fast Ctrl-C stops a command (the README: "within a second", exit 130).

    python bench/ctrl_c.py [--json] [--repeat R]

Each case starts the command in a fresh process of its own session, waits until it is
where Ctrl-C is hardest to hear, sends SIGINT to its process group (as a terminal does)
and times from the signal to the command's exit:

- ``schedule``: the exact open-loop search at N = 45 with gap 0 (minutes of work, silent),
  2 s after main() started;
- ``closed-loop``: closed-loop planning at N = 100, a = 3, once its status line shows Step 2;
- ``hung-step``: ``run`` on the test FMU whose doStep never returns (tests/fmus/Faulty,
  fault 2), once the plant's process sleeps in it;
- ``campaign``: ``montecarlo --workers 2`` on the same FMU, once both workers' plants hang.

Target (issue 29; the tests check only the exit status and what is left, so that they hold
on a loaded machine): at most 1 s in every case on this 2-core machine when it is idle.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FAULTY = Path(__file__).resolve().parents[1] / "tests" / "fmus" / "Faulty"
CLI = [
    sys.executable,
    "-c",
    "import sys; from onoff_cosim.orchestrator.cli.main import main; print('main', file=sys.stderr, flush=True); "
    "sys.exit(main(sys.argv[1:]))",
]


def _scenario(folder: Path, name: str, text: str) -> str:
    path = folder / f"{name}.toml"
    path.write_text('[scenario]\nextends = "paper-smsu"\n' + text)
    return str(path)


def _hanging(folder: Path) -> str:
    plant = f'[plant]\nfmu = "{FAULTY}"\nstep_timeout = 600\n'
    return _scenario(folder, "hang", plant + "[plant.parameters]\nfault = 2\nfault_time = 1e-3\n")


def _descendants(pid: int) -> list[int]:
    rows = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError):
            text = stat.read_text()
            rows.append((int(stat.parent.name), int(text[text.rindex(")") + 2 :].split()[1])))
    found, frontier = [], [pid]
    while frontier:
        below = frontier.pop()
        kids = [p for p, parent in rows if parent == below]
        found += kids
        frontier += kids
    return found


def _paused(pid: int) -> int:
    """How many processes below ``pid`` sleep in pause() (the Faulty FMU's hung doStep)."""
    count = 0
    for p in _descendants(pid):
        with contextlib.suppress(OSError):
            count += Path(f"/proc/{p}/wchan").read_text().endswith("pause")
    return count


def _read_until(proc, marker: bytes) -> None:
    seen = b""
    while marker not in seen:
        chunk = proc.stderr.read1(4096)
        if not chunk:
            raise RuntimeError(f"the command ended before {marker!r}: {seen[-300:]!r}")
        seen += chunk


def _interrupt(argv: list[str], ready) -> dict:
    """Start ``argv``, wait for ``ready(proc)``, SIGINT its group, time the exit."""
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        ready(proc)
        t0 = time.perf_counter()
        os.killpg(proc.pid, signal.SIGINT)
        code = proc.wait(timeout=120)
        return {"seconds": time.perf_counter() - t0, "status": code}
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stderr.close()


def _await_paused(count: int):
    def ready(proc) -> None:
        deadline = time.monotonic() + 300
        while _paused(proc.pid) < count:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("the plant never hung")
            time.sleep(0.05)

    return ready


def cases(folder: Path) -> dict:
    exact = _scenario(folder, "exact", "[task]\nN = 45\n[planning]\nopen_loop_gap = 0.0\ntime_limit = 600.0\n")
    closed_loop = '[task]\nN = 100\n[sensing]\nmeasurements = 3\n[planning]\nobjective = "closed-loop"\n'
    closed = _scenario(folder, "closed", closed_loop)
    hang = _hanging(folder)

    def after_main(proc) -> None:
        _read_until(proc, b"main")
        time.sleep(2.0)

    return {
        "schedule": lambda: _interrupt(CLI + ["schedule", exact, "--json", "--replan"], after_main),
        "closed-loop": lambda: _interrupt(
            CLI + ["schedule", closed, "--replan"], lambda proc: _read_until(proc, b"Step 2, ")
        ),
        "hung-step": lambda: _interrupt(CLI + ["run", hang, "--rrd", str(folder / "r.rrd")], _await_paused(1)),
        "campaign": lambda: _interrupt(
            CLI + ["montecarlo", hang, "--samples", "100", "--workers", "2", "--out", str(folder / "mc"), "--quiet"],
            _await_paused(2),
        ),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--repeat", type=int, default=3, help="interruptions per case (median and worst reported)")
    args = parser.parse_args()
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in cases(Path(tmp)):
            runs = []
            for _ in range(args.repeat):
                with tempfile.TemporaryDirectory(dir=tmp) as sub:
                    runs.append(cases(Path(sub))[name]())
            seconds = [r["seconds"] for r in runs]
            result[name] = {
                "median_s": statistics.median(seconds),
                "worst_s": max(seconds),
                "statuses": sorted({r["status"] for r in runs}),
                "within_1_s": max(seconds) <= 1.0,
            }
            if not args.json:
                r = result[name]
                print(f"{name:12s} median {r['median_s']:.3f} s  worst {r['worst_s']:.3f} s  exit {r['statuses']}")
    if args.json:
        print(json.dumps(result))


if __name__ == "__main__":
    main()
