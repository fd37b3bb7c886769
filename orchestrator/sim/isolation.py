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

import contextlib
import multiprocessing as mp
import os
import signal
import sys
import time
from multiprocessing import sharedctypes

import numpy as np

from onoff_cosim.plant_fmu import FMUError, FMUStepError, release_unpacked, unpack_fmu

from ..config.limits import format_bytes
from ..errors import UserError
from .fmuplant import FMUPlant, MappedFMU, check_design_model
from .plant import Counters, Period, PlantError

__all__ = [
    "Child",
    "ChildFailure",
    "FMUChild",
    "IsolatedPlant",
    "die_with_parent",
    "dies_with_this_process",
    "step_error",
]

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


def dies_with_this_process():
    """A ``preexec_fn`` for :class:`subprocess.Popen` that makes the program it starts die with
    this process (Linux ``PR_SET_PDEATHSIG``, which an exec keeps), or None elsewhere. Linux
    signals the child when the thread that started it ends: start it from the main thread.
    ``prctl`` is looked up before the fork, so the child only calls it; a parent that died
    before the call took effect ends the child at once."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    try:
        prctl = ctypes.CDLL("libc.so.6", use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    parent = os.getpid()

    def tie() -> None:
        prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        if os.getppid() != parent:
            os._exit(1)

    return tie


def _reply_for(exc: BaseException) -> tuple:
    if isinstance(exc, FMUStepError):
        return ("step", (str(exc), exc.step, exc.time, getattr(exc, "partial", None)))
    if isinstance(exc, UserError | FMUError):
        return ("user", str(exc))
    return ("step", (f"{type(exc).__name__}: {exc}", None, None, None))  # a bug: the run stops with its text


def _limit_memory(limit: int | None) -> None:
    """In the child: let it map at most ``limit`` bytes beyond what it holds now (RLIMIT_AS,
    so that an FMU that allocates without bound gets NULL from malloc, not the machine)."""
    if not limit:
        return
    import resource

    with open("/proc/self/statm") as f:
        mapped = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    resource.setrlimit(resource.RLIMIT_AS, (mapped + int(limit), mapped + int(limit)))


def _serve(conn, factory, progress, memory_limit: int | None) -> None:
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
    _limit_memory(memory_limit)

    def heartbeat() -> None:
        progress.value += 1

    heartbeat.count = lambda: progress.value  # for a host that marks where its runs start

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


def _fork(target, *args) -> int:
    """Run ``target(*args)`` in a forked child in a process group of its own; its pid.

    ``os.fork`` rather than ``multiprocessing``: a ``dask worker`` is a daemonic process,
    and multiprocessing refuses children to those. The group is set on both sides of the
    fork (no window in which a kill of the group misses the child), so that whatever the
    FMU forks in turn is ended with it."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child, measured by the tests through the parent
        code = 0
        try:
            os.setpgid(0, 0)
            target(*args)
        except BaseException:
            code = 1
        finally:
            os._exit(code)
    try:
        os.setpgid(pid, pid)
    except OSError:  # the child got there first (or has already exited)
        pass
    return pid


class Child:
    """An object living in a forked child process, called through a pipe (see the module)."""

    def __init__(self, factory, *, step_timeout: float, name: str, memory_limit: int | None = None):
        self.step_timeout, self.name, self.memory_limit = float(step_timeout), name, memory_limit
        self._progress = sharedctypes.RawValue("q", 0)
        self._conn, child = mp.Pipe()
        self._status = None  # the wait status, once the child has ended and been reaped
        self._busy = False  # a request is out and its answer not yet in

        def serve() -> None:  # in the child: its copy of the parent's end closed, so a dead parent reads as EOF
            self._conn.close()
            _serve(child, factory, self._progress, memory_limit)

        self._pid = _fork(serve)
        child.close()
        try:
            self._wait(None)
        except BaseException:
            self.close()
            raise

    def _ended(self) -> bool:
        """Whether the child has ended; it is left unreaped (a zombie keeps its pid and group
        reserved until :meth:`_reap`, so that no other process is ever signalled)."""
        if self._status is not None:
            return True
        try:
            return os.waitid(os.P_PID, self._pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None
        except ChildProcessError:
            return True

    @property
    def progress(self) -> int:
        """The communication steps the child has done so far (readable after it died)."""
        return self._progress.value

    @property
    def alive(self) -> bool:
        return self._pid is not None and not self._ended()

    def call(self, op: str, *args, on_event=None, **kwargs):
        """``obj.op(*args, **kwargs)`` in the child; its events go to ``on_event`` as they come.

        Errors raised in the child come back as themselves (FMUStepError, PlantError); a
        dead or stalled child raises :class:`ChildFailure`.
        """
        return self.answer(self.request(op, *args, **kwargs), on_event=on_event)

    def request(self, op: str, *args, **kwargs) -> int:
        """Send ``obj.op(*args, **kwargs)`` to the child and return at once (the child works on
        it while this process does something else); :meth:`answer` with what this returns
        waits for the answer, as :meth:`call` does. One request at a time."""
        if not self.alive:
            raise ChildFailure("the FMU process is no longer running", 0)
        start = self._progress.value  # before the request: the child may step before we look again
        self._busy = True
        self._conn.send((op, args, kwargs))
        return start

    def answer(self, start: int, *, on_event=None):
        """The answer to the request :meth:`request` sent (``start``: what it returned), with its
        errors, a death or a stall (no step for ``step_timeout`` from now) as :meth:`call` has them."""
        return self._wait(on_event, start)

    def _wait(self, on_event, start: int | None = None):
        start = self._progress.value if start is None else start
        last = self._progress.value
        since = time.monotonic()
        while True:
            while not self._conn.poll(_SLICE):
                if self._ended():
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
                self._settle(1.0)
                raise ChildFailure(self._died(), self._progress.value - start) from None
            if status != "event":
                break
            if on_event is not None:
                on_event(payload)
        self._busy = False
        if status == "ok":
            return payload
        if status == "user":
            raise PlantError(payload)
        message, step, t, partial = payload
        exc = FMUStepError(message + self.memory_note(message), step=step, time=t)
        exc.partial = partial
        raise exc

    def memory_note(self, text: str) -> str:
        """Why a failure may be the memory limit (its MemoryError, or the FMU's own words)."""
        if self.memory_limit and ("MemoryError" in text or "out of memory" in text.lower()):
            return f" (the plant exceeded [plant] memory_limit = {format_bytes(self.memory_limit)})"
        return ""

    def _died(self) -> str:
        self._settle(1.0)
        status, usage = self._reap()
        code = os.waitstatus_to_exitcode(status) if status is not None else None
        why = f"the FMU process exited unexpectedly (status {code})"
        if code is not None and code < 0:
            why = f"the FMU process died with signal {signal.Signals(-code).name}"
        peak = usage.ru_maxrss * 1024 if usage is not None else 0
        if self.memory_limit and peak >= 0.8 * self.memory_limit:
            why += f": the plant exceeded [plant] memory_limit = {format_bytes(self.memory_limit)}"
        return why

    def _settle(self, seconds: float) -> None:
        """Wait up to ``seconds`` for the child to end (unreaped)."""
        deadline = time.monotonic() + seconds
        while not self._ended() and time.monotonic() < deadline:
            time.sleep(0.01)

    def _reap(self):
        """Kill what is left of the child's process group (what the FMU forked), then reap the
        child: its wait status and resource usage (None, None if it was reaped already)."""
        if self._status is not None or self._pid is None:
            return self._status, None
        with contextlib.suppress(OSError):
            os.killpg(self._pid, signal.SIGKILL)
        try:
            _, self._status, usage = os.wait4(self._pid, 0)
        except ChildProcessError:
            self._status, usage = 0, None
        return self._status, usage

    def _kill(self) -> None:
        if self._pid is not None and not self._ended():
            with contextlib.suppress(OSError):
                os.killpg(self._pid, signal.SIGKILL)
            self._settle(2.0)

    def close(self) -> None:
        """End the child: politely if it is idle and still answers, at once by SIGKILL if it
        is in the middle of a call (Ctrl-C during a hung step); its process group with it."""
        if self._pid is None:
            return
        if not self._busy and not self._ended():
            try:
                self._conn.send(("close", (), {}))
                if self._conn.poll(2.0):
                    self._conn.recv()
            except (OSError, EOFError):
                pass
            self._settle(2.0)
        self._kill()
        self._reap()
        self._pid = None
        self._conn.close()


class FMUChild(Child):
    """A :class:`Child` hosting ``make(unzipdir, heartbeat, send_event)``, an object built on
    the FMU of ``mapped`` (``heartbeat.count()`` reads the counter the heartbeat bumps): the FMU
    unpacked for it (within ``[plant] max_unpacked``) and handed back when it ends, the child
    held to ``[plant] memory_limit`` and ``step_timeout`` (default ``[plant] step_timeout``)."""

    def __init__(self, mapped: MappedFMU, make, *, step_timeout: float | None = None):
        spec = mapped.spec
        unzipdir = self._unzipdir = unpack_fmu(mapped.info, max_bytes=spec.max_unpacked_bytes)
        timeout = spec.step_timeout if step_timeout is None else step_timeout
        try:
            super().__init__(
                lambda heartbeat, send_event: make(unzipdir, heartbeat, send_event),
                step_timeout=timeout,
                name=mapped.name,
                memory_limit=spec.memory_limit_bytes,
            )
        except BaseException:
            self._release()
            raise

    def close(self) -> None:
        """End the child, then hand the unpacked FMU back (also after a crash)."""
        super().close()
        self._release()

    def _release(self) -> None:
        if self._unzipdir is not None:
            release_unpacked(self._unzipdir)
            self._unzipdir = None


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

    def __init__(self, mapped: MappedFMU, *, step_timeout: float | None = None, notes: bool = True):
        """``notes=False``: the FMU's notes (state nominals taken as 1, say) are kept to the
        child, for a probe whose run, next, says them."""
        self.mapped, self.spec, self.info, self.identity = mapped, mapped.spec, mapped.info, mapped.identity
        self.messages: list[str] = []
        self._state = self._measured = None
        self._child = None

        def make(unzipdir, heartbeat, _send_event):
            plant = _ReadingPlant(mapped, unzipdir=unzipdir, notes=notes)
            plant.heartbeat = heartbeat
            FMUPlant.check_reset(plant, np.zeros(len(mapped.spec.map.state)), say=notes)
            return plant

        try:
            self._child = FMUChild(mapped, make, step_timeout=step_timeout)
        except ChildFailure as failure:
            raise step_error(mapped.name, failure, k=None, steps_before=0, substeps=1, h=0.0) from None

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
        """End the child and hand back the unpacked FMU (also after a crash)."""
        if self._child is not None:
            self._child.close()
            self._child = None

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


def probe_design_model(mapped: MappedFMU, model, *, notes: bool = False) -> None:
    """The probe of a run (:func:`.fmuplant.check_design_model`), in a child process of its
    own, before any planning: a model that does not fit is refused in a second, not after the
    planning (which can take minutes). A plant that fails while probed is a :class:`RunFailed`
    (exit 3). ``notes``: say what the FMU's check finds (a broken reset, state nominals), for a
    campaign, whose workers keep theirs to themselves; a run's own plant says its notes."""
    from ..errors import RunFailed

    try:
        plant = IsolatedPlant(mapped, notes=notes)
    except FMUStepError as exc:
        raise RunFailed(f"{mapped.name} failed before the run, while it was loaded and probed: {exc}") from None
    try:
        check_design_model(plant, model)
    except FMUStepError as exc:
        why = f"{mapped.name} failed before the run, while it was loaded and probed (one control period from x(0))"
        raise RunFailed(f"{why}: {exc}") from None
    finally:
        plant.close()
