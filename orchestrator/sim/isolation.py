"""Native plant code in a child process: a crash or a hang costs the run, not the tool.

A :class:`Child` hosts one object built in a forked child process and answers method
calls through a pipe: the host of a whole closed loop (:mod:`.master`, one round trip
per run, its events streamed back as they happen) or an :class:`FMUPlant`
(:class:`IsolatedPlant`, one round trip per control period, for ``identify``). The child
bumps a shared counter after every communication step. The parent waits for each answer
in slices of 0.2 s, so Ctrl-C is seen at once. A call that sees no step finish for
``step_timeout`` seconds ends the child, and so does a child that dies (a segfault, an
abort). Either way the parent gets a :class:`ChildFailure` that says why and how many
steps were done. The child ignores Ctrl-C (the parent handles it) and dies with its
parent (Linux ``PR_SET_PDEATHSIG``), so no process is left behind.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import shutil
import signal
import sys
import time

import numpy as np

from onoff_cosim.plant_fmu import FMUError, FMUStepError, unpack_fmu

from ..errors import UserError
from .fmuplant import FMUPlant, MappedFMU
from .plant import Counters, Period, PlantError

__all__ = ["Child", "ChildFailure", "IsolatedPlant", "die_with_parent", "step_error"]

_SLICE = 0.2  # seconds between checks of the child while waiting for an answer


class ChildFailure(Exception):
    """The child died or stopped making progress; ``steps`` communication steps were done in the call."""

    def __init__(self, why: str, steps: int):
        super().__init__(why)
        self.why, self.steps = why, steps


def die_with_parent() -> None:
    """Ask Linux to kill this process when its parent dies (no orphans under PID 1)."""
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except OSError:
            pass


def _reply_for(exc: BaseException) -> tuple:
    if isinstance(exc, FMUStepError):
        return ("step", (str(exc), exc.step, exc.time, getattr(exc, "partial", None)))
    if isinstance(exc, UserError | FMUError):
        return ("user", str(exc))
    return ("step", (f"{type(exc).__name__}: {exc}", None, None, None))  # a bug: the run stops with its text


def _serve(conn, factory, progress) -> None:
    """The child: build the object (``factory(heartbeat, send_event)``) and answer calls until closed."""
    import faulthandler

    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    faulthandler.disable()  # a native crash here is reported by the parent, with its signal
    # Native code that prints (an FMU's banner) must not reach the parent's stdout, which may
    # carry --json or a --stdout recording: file descriptor 1 becomes stderr here.
    sys.stdout.flush()
    os.dup2(2, 1)

    def heartbeat() -> None:
        progress.value += 1

    def send_event(event) -> None:
        conn.send(("event", event))

    try:
        obj = factory(heartbeat, send_event)
    except BaseException as exc:
        conn.send(_reply_for(exc))
        return
    conn.send(("ok", None))
    while True:
        try:
            op, a, kw = conn.recv()
        except (EOFError, OSError):
            break
        try:
            conn.send(("ok", getattr(obj, op)(*a, **kw)))
        except BaseException as exc:
            conn.send(_reply_for(exc))
        if op == "close":
            break


class Child:
    """An object living in a forked child process, called through a pipe (see the module)."""

    def __init__(self, factory, *, step_timeout: float, name: str):
        self.step_timeout, self.name = float(step_timeout), name
        ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        self._progress = ctx.RawValue("q", 0)
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, factory, self._progress), daemon=True)
        self._proc.start()
        child.close()
        try:
            self._wait(None)
        except BaseException:
            self.close()
            raise

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.is_alive()

    def call(self, op: str, *args, on_event=None, **kwargs):
        """``obj.op(*args, **kwargs)`` in the child; its events go to ``on_event`` as they come.

        Errors raised in the child come back as themselves (FMUStepError, PlantError); a
        dead or stalled child raises :class:`ChildFailure`.
        """
        if not self.alive:
            raise ChildFailure("the FMU process is no longer running", 0)
        start = self._progress.value  # before the request: the child may step before we look again
        self._conn.send((op, args, kwargs))
        return self._wait(on_event, start)

    def _wait(self, on_event, start: int | None = None):
        start = self._progress.value if start is None else start
        last = self._progress.value
        since = time.monotonic()
        while True:
            while not self._conn.poll(_SLICE):
                if not self._proc.is_alive():
                    raise ChildFailure(self._died(), self._progress.value - start)
                now = self._progress.value
                if now != last:
                    last, since = now, time.monotonic()
                elif time.monotonic() - since > self.step_timeout:
                    self._kill()
                    why = f"no communication step finished within step_timeout = {self.step_timeout:g} s"
                    raise ChildFailure(why, self._progress.value - start)
            try:
                status, payload = self._conn.recv()
            except (EOFError, OSError):
                self._proc.join(1.0)
                raise ChildFailure(self._died(), self._progress.value - start) from None
            if status != "event":
                break
            if on_event is not None:
                on_event(payload)
        if status == "ok":
            return payload
        if status == "user":
            raise PlantError(payload)
        message, step, t, partial = payload
        exc = FMUStepError(message, step=step, time=t)
        exc.partial = partial
        raise exc

    def _died(self) -> str:
        code = self._proc.exitcode
        if code is not None and code < 0:
            return f"the FMU process died with signal {signal.Signals(-code).name}"
        return f"the FMU process exited unexpectedly (status {code})"

    def _kill(self) -> None:
        if self._proc is not None and self._proc.is_alive():
            self._proc.kill()
            self._proc.join(2.0)

    def close(self) -> None:
        """End the child: politely if it still answers, else by SIGKILL."""
        proc, self._proc = self._proc, None
        if proc is None:
            return
        if proc.is_alive():
            try:
                self._conn.send(("close", (), {}))
                if self._conn.poll(2.0):
                    self._conn.recv()
            except (OSError, EOFError):
                pass
            proc.join(2.0)
        if proc.is_alive():
            proc.kill()
            proc.join(2.0)
        self._conn.close()


def step_error(name: str, failure: ChildFailure, *, k: int | None, steps_before: int, substeps: int, h: float):
    """The :class:`FMUStepError` of a child failure, at the step and time the child had reached."""
    done = steps_before + failure.steps
    if k is None and done == 0:
        return FMUStepError(f"{name} while loading it: {failure.why}")
    k = done // substeps if k is None else k
    return FMUStepError(f"{name}: {failure.why}", step=k, time=done * h)


class IsolatedPlant:
    """An :class:`FMUPlant` in a child process, one round trip per control period."""

    kind = "fmu"

    def __init__(self, mapped: MappedFMU, *, step_timeout: float | None = None):
        self.mapped, self.spec, self.info, self.identity = mapped, mapped.spec, mapped.info, mapped.identity
        self.messages: list[str] = []
        self._state = self._measured = None
        self._child = None
        self._unzipdir = unpack_fmu(self.info)
        unzipdir = self._unzipdir

        def factory(heartbeat, _send_event):
            plant = _ReadingPlant(mapped, unzipdir=unzipdir)
            plant.heartbeat = heartbeat
            FMUPlant.check_reset(plant, np.zeros(len(mapped.spec.map.state)))
            return plant

        timeout = step_timeout if step_timeout is not None else mapped.spec.step_timeout
        try:
            self._child = Child(factory, step_timeout=timeout, name=mapped.name)
        except ChildFailure as failure:
            self.close()
            raise step_error(mapped.name, failure, k=None, steps_before=0, substeps=1, h=0.0) from None
        except BaseException:
            self.close()
            raise

    def _call(self, op: str, *args, k: int, **kwargs):
        m = self.mapped
        try:
            return self._child.call(op, *args, **kwargs)
        except ChildFailure as failure:
            raise step_error(m.name, failure, k=k, steps_before=k * m.substeps, substeps=m.substeps, h=m.h) from None

    def start(self, x0) -> None:
        self._state, self._measured = self._call("start", list(map(float, x0)), k=0)

    def hold(self, k: int, bit: int, w, *, trace: bool = False) -> Period | None:
        period, self._state, self._measured = self._call("hold", k, int(bit), w, trace=trace, k=k)
        return period

    def state(self):
        """The state outputs read right after the last start or hold (no round trip)."""
        return self._state.copy()

    def measured(self):
        """The measured outputs read right after the last start or hold (no round trip)."""
        return self._measured.copy()

    def counters(self) -> Counters:
        try:
            return self._call("counters", k=0)
        except FMUStepError:
            return Counters()

    def close(self) -> None:
        """End the child and remove the unpacked FMU (also after a crash)."""
        if self._child is not None:
            self._child.close()
            self._child = None
        if self._unzipdir:
            shutil.rmtree(self._unzipdir, ignore_errors=True)
            self._unzipdir = None

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass


class _ReadingPlant(FMUPlant):
    """The child's FMUPlant: start and hold answer with the outputs read right after them."""

    def start(self, x0):
        super().start(x0)
        return self.state(), self.measured()

    def hold(self, k, bit, w, *, trace=False):
        return super().hold(k, bit, w, trace=trace), self.state(), self.measured()
