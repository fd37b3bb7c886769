"""An export on a named microcontroller (issue 32): cross-compiled for it, its updates timed
by emulation, its RAM, ROM and stack measured on the target's own image.

``export-controller --target cortex-m4f`` builds the export's C with the harness of
``csrc/target/onoff_harness.c`` (the one file that calls the controller) twice: for this
machine, as a shared library that runs many seeds natively to find the seeds whose tail
search visits most nodes, and for the target, a Cortex-M4F image (thumbv7em, the
single-precision FPU fpv4-sp-d16, hard-float ABI; double arithmetic is compiler-rt's soft
float) linked by zig's ``cc`` from PyPI. The image runs in ``unicorn`` (PyPI), a CPU emulator:
``onoff_init``, then every ``onoff_step`` of a run, on the measurements the host's run of the
same seed took, its decisions checked bit for bit against the host's.

What is measured, per call of the controller:

- the instructions it executed: a block hook in C (``csrc/target/onoff_count.c``) adds each
  executed block's instructions, decoded from its first halfword (a Thumb-2 halfword
  beginning 0b11101, 0b11110 or 0b11111 starts a 32-bit instruction), so an instruction of an
  IT block whose condition fails counts too (on the M4 it takes its cycle); those inside
  compiler-rt (the soft-float library) apart, the harness's own few left out;
- the stack it used: the stack is painted with a pattern before the call and scanned after,
  from the stack pointer at the controller's entry down to the deepest word written;

and, of the image: the RAM, ``sizeof(onoff_controller)`` in the target's ABI (a constant of
the image), and the ROM, its code and constant data (``.text``, ``.rodata``, ``.data``,
compiler-rt included) less the harness's.

unicorn is not cycle-accurate: the time of a step is its instructions at :data:`CPI_BOUND`
cycles each (the bound stated and checked against the deadline; the Cortex-M4 runs most
instructions in one cycle, loads, branches and the FPU's divide take more, flash wait states
aside) and, for the range, at :data:`CPI_LOW`, at the clock (``--clock``, 80 MHz unless
given). The worst case is the worst measured over the runs emulated, not a static bound.
An update must finish within its deadline, (1 + delay) Ts with ``[sensing] delay``; every
other step within Ts.

A solve that overruns it can be bounded: :func:`node_cost` measures an update's
instructions against the head nodes its tail search visits, and :func:`budget_from_fit`
turns the conservative line of that fit into the node budget (``ONOFF_NODE_BUDGET``) the
deadline allows; ``export-controller`` (``package._auto_budget``) rebuilds the export with it
and measures it again."""

from __future__ import annotations

import ctypes
import importlib.util
import math
import struct
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from onoff_cosim.controller.model import DesignModel
from onoff_cosim.controller.noise import draw_noise

from ..errors import UserError
from .tails import C_FLAGS, CSRC, compiler, run_tool

__all__ = [
    "CPI_BOUND",
    "CPI_LOW",
    "EXTRA",
    "TARGETS",
    "HostController",
    "Image",
    "Target",
    "TargetController",
    "budget_from_fit",
    "build_counter",
    "build_host_library",
    "build_image",
    "closed_loop_runs",
    "emulate",
    "measure_target",
    "node_cost",
    "require_target_tools",
]

#: The install that brings the target tools.
EXTRA = "pip install 'onoff-cosim[target]'"

#: Cycles an instruction: the range a step's time is given in, the upper one its bound.
CPI_LOW, CPI_BOUND = 1.25, 2.0

#: The harness (the one file that calls the controller).
HARNESS = CSRC / "target" / "onoff_harness.c"

#: The harness's own symbols (left out of the figures).
HARNESS_PREFIX = "harness_"

#: The seeds run on the host to find the worst ones, and the worst seeds (most tail-search
#: nodes) of each update emulated first; then the others in seed order, until the
#: instructions emulated reach the budget (some 10 s of emulation).
HOST_SEEDS, WORST_SEEDS, EMULATION_BUDGET = 1000, 5, 3e8

#: The seed sequence of the draws (numpy's ``default_rng([SEED_ROOT, seed])``).
SEED_ROOT = 32

_STACK_TOP, _STACK_SIZE = 0x2002_0000, 0x4000  # SRAM of the emulated part
_RETURN = 0x0000_1000  # where a call returns to: the emulation stops there
_PAINT = 0xA5


@dataclass(frozen=True)
class Target:
    """A microcontroller the export builds for: zig's target triple and CPU (with its FPU) and
    the flags a firmware build of it uses."""

    name: str
    triple: str
    cpu: str
    description: str
    flags: tuple[str, ...] = ()

    def cc_flags(self) -> list[str]:
        return [f"--target={self.triple}", f"-mcpu={self.cpu}", *self.flags]


#: The targets ``--target`` names. zig's ``-mcpu=cortex_m4`` alone has no FPU (and ignores
#: ``-mfpu``): ``+vfp4d16sp`` adds the M4F's single-precision fpv4-sp-d16.
TARGETS = {
    "cortex-m4f": Target(
        "cortex-m4f",
        "thumb-freestanding-eabihf",
        "cortex_m4+vfp4d16sp",
        "Arm Cortex-M4F (thumbv7em, fpv4-sp-d16 single-precision FPU, hard-float ABI)",
        (
            "-mthumb",
            "-mfloat-abi=hard",
            "-fomit-frame-pointer",
            "-fno-unwind-tables",
            "-fno-asynchronous-unwind-tables",
        ),
    ),
}


def require_target_tools() -> None:
    """A :class:`UserError` naming the extra to install when ziglang or unicorn is absent."""
    missing = [m for m in ("ziglang", "unicorn") if importlib.util.find_spec(m) is None]
    if missing:
        raise UserError(
            f"--target needs {' and '.join(missing)} (the cross compiler and the emulator), not installed: {EXTRA}"
        )


def _zig_cc() -> list[str]:
    return [sys.executable, "-m", "ziglang", "cc"]


def zig_version() -> str:
    return run_tool([sys.executable, "-m", "ziglang", "version"], "zig version").strip()


def _harness_sources(folder: Path, ident: str) -> list[str]:
    return [str(HARNESS), *(str(folder / s) for s in ("onoff_controller.c", "onoff_tail.c", f"{ident}_plan.c"))]


def build_image(folder: Path, ident: str, out: Path, target: Target) -> Path:
    """The target image of the export in ``folder`` (plan ``<ident>_plan``) with the harness:
    an ELF linked by zig (``--gc-sections``: what the controller needs, compiler-rt's soft
    float included), entry ``harness_init``."""
    command = [*_zig_cc(), *target.cc_flags(), *C_FLAGS, "-ffunction-sections", "-fdata-sections"]
    command += [f"-DONOFF_HARNESS_PLAN={ident}_plan", "-I", str(folder)]
    command += ["-Wl,--gc-sections", "-Wl,-e,harness_init"]
    for symbol in ("harness_step", "harness_sizeof_controller", "harness_sizeof_real"):
        command.append(f"-Wl,-u,{symbol}")
    command += ["-o", str(out), *_harness_sources(folder, ident)]
    proc = subprocess.run(command, capture_output=True, text=True)
    if proc.returncode != 0:
        raise UserError(f"cross-compiling the export for {target.name} failed:\n{(proc.stdout + proc.stderr)[-3000:]}")
    return out


def build_host_library(folder: Path, ident: str, out: Path) -> Path:
    """The export with the harness as a shared library of this machine (:class:`HostController`)."""
    command = [compiler(), *C_FLAGS, "-shared", "-fPIC", f"-DONOFF_HARNESS_PLAN={ident}_plan", "-I", str(folder)]
    run_tool([*command, "-o", str(out), *_harness_sources(folder, ident)], "compiling the export for this machine")
    return out


# -- the image -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Symbol:
    name: str
    value: int
    size: int
    kind: str  # "func" or "object"
    section: str


@dataclass
class Image:
    """A 32-bit little-endian ARM ELF executable: its loadable segments, sections and symbols
    (a reader of the few ELF tables needed, after the System V ABI's ``Elf32_Ehdr``,
    ``Elf32_Phdr``, ``Elf32_Shdr`` and ``Elf32_Sym``)."""

    path: Path
    entry: int = 0
    segments: list[tuple[int, bytes, int]] = field(default_factory=list)  # (address, file bytes, memory size)
    sections: dict[str, tuple[int, int, int]] = field(default_factory=dict)  # name -> (address, size, flags)
    symbols: dict[str, Symbol] = field(default_factory=dict)
    all_symbols: list[Symbol] = field(default_factory=list)  # static names may repeat

    @classmethod
    def read(cls, path: Path) -> Image:
        data = Path(path).read_bytes()
        if data[:4] != b"\x7fELF" or data[4] != 1 or data[5] != 1:
            raise UserError(f"{path}: not a 32-bit little-endian ELF file")
        (machine,) = struct.unpack_from("<H", data, 18)
        if machine != 40:  # EM_ARM
            raise UserError(f"{path}: an ELF file for machine {machine}, not ARM")
        entry, phoff, shoff = struct.unpack_from("<III", data, 24)
        phentsize, phnum, shentsize, shnum, shstrndx = struct.unpack_from("<HHHHH", data, 42)
        image = cls(Path(path), entry)
        for i in range(phnum):
            p_type, off, vaddr, _paddr, filesz, memsz, _flags, _align = struct.unpack_from(
                "<8I", data, phoff + i * phentsize
            )
            if p_type == 1 and memsz:  # PT_LOAD
                image.segments.append((vaddr, data[off : off + filesz], memsz))
        heads = [struct.unpack_from("<10I", data, shoff + i * shentsize) for i in range(shnum)]

        def string(table: int, at: int) -> str:
            start = heads[table][4] + at
            return data[start : data.index(b"\0", start)].decode("utf-8", "replace")

        names = [string(shstrndx, h[0]) for h in heads]
        for name, h in zip(names, heads, strict=True):
            image.sections[name] = (h[3], h[5], h[2])
        for h in heads:
            if h[1] != 2:  # SHT_SYMTAB
                continue
            for j in range(h[5] // 16):
                st_name, value, size, info, _other, shndx = struct.unpack_from("<IIIBBH", data, h[4] + 16 * j)
                kind = {1: "object", 2: "func"}.get(info & 0xF)
                if kind is None or not st_name or shndx == 0 or shndx >= len(names):
                    continue
                name = string(h[6], st_name)
                symbol = Symbol(name, value & ~1 if kind == "func" else value, size, kind, names[shndx])
                image.symbols.setdefault(name, symbol)  # a static name two files share: the first
                image.all_symbols.append(symbol)
        return image

    def functions(self) -> list[Symbol]:
        """The functions, one per address (compiler-rt's aliases share theirs), by address."""
        seen: dict[int, Symbol] = {}
        for s in self.all_symbols:
            if s.kind == "func" and s.size:
                keep = seen.get(s.value)
                if keep is None or _rank(s.name) < _rank(keep.name):
                    seen[s.value] = s
        return sorted(seen.values(), key=lambda s: s.value)

    def rom(self) -> dict:
        """Code and constant data that link (``.text``, ``.rodata``, ``.data``, unwind tables),
        the harness's symbols left out, with the share of compiler-rt."""
        flash = sum(size for name, (_a, size, flags) in self.sections.items() if flags & 2 and _in_flash(name))
        harness = sum(s.size for s in self.all_symbols if s.name.startswith(HARNESS_PREFIX) and s.section != ".bss")
        library = sum(s.size for s in self.functions() if is_library(s.name))
        return {"rom_bytes": flash - harness, "library_bytes": library}


def _in_flash(section: str) -> bool:
    return section.startswith((".text", ".rodata", ".data", ".ARM.exidx", ".ARM.extab"))


def _rank(name: str) -> tuple:
    """Which of a function's aliases names it: the ABI's ``__aeabi_`` name first."""
    return (not name.startswith("__aeabi_"), name.startswith("compiler_rt."), name)


def is_library(name: str) -> bool:
    """A function of compiler-rt (zig's names it ``compiler_rt.<file>.<name>``, and its exports
    ``__<name>``), not of the export: the soft-float arithmetic of the target."""
    return name.startswith(("compiler_rt.", "__"))


def thumb_instructions(code: bytes) -> int:
    """The Thumb-2 instructions in ``code``: a halfword whose top five bits are 0b11101,
    0b11110 or 0b11111 begins a 32-bit instruction, any other is a 16-bit one (Arm ARM,
    A5.1 "Thumb instruction set encoding")."""
    count, i, n = 0, 0, len(code) - 1
    while i < n:
        i += 4 if (code[i + 1] >> 3) >= 0b11101 else 2
        count += 1
    return count


# -- calling the controller ----------------------------------------------------------------------


@dataclass(frozen=True)
class StepResult:
    """One call of the controller: what it decided, and (on the target) what it cost."""

    status: int
    bit: int
    updated: int
    nodes: int
    budget_hit: int = 0
    tail_gap: float = 0.0  # the update's cost less the bound of what its stopped search left
    instructions: int = 0
    library: int = 0  # of which inside compiler-rt
    stack: int = 0
    complete: bool = True  # False: stopped at the instruction limit


class HostController:
    """The export with the harness, run natively through ctypes (the worst seeds' search)."""

    def __init__(self, library: Path, outputs: int):
        lib = self._lib = ctypes.CDLL(str(library))
        size = ctypes.c_uint32.in_dll(lib, "harness_sizeof_real").value
        real = {4: ctypes.c_float, 8: ctypes.c_double}[size]
        self.real_size = size
        self._y = (real * max(1, outputs)).in_dll(lib, "harness_y")
        self._have = ctypes.c_int32.in_dll(lib, "harness_have")
        self._bit = ctypes.c_uint8.in_dll(lib, "harness_bit")
        self._updated = ctypes.c_int32.in_dll(lib, "harness_updated")
        self._nodes = ctypes.c_uint32.in_dll(lib, "harness_nodes")
        self._budget = ctypes.c_int32.in_dll(lib, "harness_budget_hit")
        self._gap = real.in_dll(lib, "harness_tail_gap")
        lib.harness_init.restype = lib.harness_step.restype = ctypes.c_int32
        lib.harness_step.argtypes = [ctypes.c_int32]

    def init(self) -> int:
        return int(self._lib.harness_init())

    def step(self, k: int, y) -> StepResult:
        self._have.value = y is not None
        if y is not None:
            for i, v in enumerate(y):
                self._y[i] = float(v)
        status = int(self._lib.harness_step(k))
        values = (self._bit.value, self._updated.value, self._nodes.value, self._budget.value, self._gap.value)
        return StepResult(status, *values)


class _Counter(ctypes.Structure):
    """``onoff_counter`` of ``csrc/target/onoff_count.c``."""

    _fields_ = [
        ("base", ctypes.c_uint64),
        ("length", ctypes.c_uint64),
        ("code", ctypes.c_void_p),
        ("kind", ctypes.c_void_p),
        ("counts", ctypes.c_uint64 * 4),
        ("outside", ctypes.c_uint64),
        ("limit", ctypes.c_uint64),
        ("stop", ctypes.c_void_p),
        ("stopped", ctypes.c_int32),
    ]


#: What a block of the image belongs to, in the counter's ``kind`` table.
_CONTROLLER, _LIBRARY, _HARNESS = 0, 1, 2


def build_counter(out: Path) -> Path:
    """The block counter (``csrc/target/onoff_count.c``) as a shared library of this machine."""
    source = CSRC / "target" / "onoff_count.c"
    run_tool([compiler(), *C_FLAGS, "-shared", "-fPIC", "-o", str(out), str(source)], "compiling the block counter")
    return out


class TargetController:
    """The target image in unicorn: each call of the harness from its entry to its return,
    its instructions counted by the block counter of ``counter`` (a library from
    :func:`build_counter`), the harness's apart (see the module's docstring)."""

    def __init__(self, image: Image, counter: Path):
        from unicorn import UC_ARCH_ARM, UC_HOOK_BLOCK, UC_HOOK_CODE, UC_MODE_MCLASS, UC_MODE_THUMB, Uc
        from unicorn.arm_const import UC_CPU_ARM_CORTEX_M4

        self.image = image
        uc = self._uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
        uc.ctl_set_cpu_model(UC_CPU_ARM_CORTEX_M4)
        pages: list[tuple[int, int]] = []
        for address, _, size in image.segments:
            pages.append((address & ~0xFFF, (address + size + 0xFFF) & ~0xFFF))
        for lo, hi in _merge(pages):
            uc.mem_map(lo, hi - lo)
        for address, data, _ in image.segments:
            uc.mem_write(address, data)
        uc.mem_map(_RETURN, 0x1000)
        uc.mem_map(_STACK_TOP - _STACK_SIZE, _STACK_SIZE)
        sym = image.symbols
        for name in ("harness_init", "harness_step", "harness_y", "harness_sizeof_controller", "onoff_step"):
            if name not in sym:
                raise UserError(f"{image.path}: the target image has no symbol {name}")
        self.ram_bytes = self._word("harness_sizeof_controller")
        self.real_size = self._word("harness_sizeof_real")
        self._entry_sp = 0
        self._count(ctypes.CDLL(str(counter)), UC_HOOK_BLOCK)
        for name in ("onoff_step", "onoff_init"):  # the stack pointer as the controller is entered
            address = sym[name].value
            uc.hook_add(UC_HOOK_CODE, self._on_entry, begin=address, end=address)

    def _count(self, lib, block_hook: int) -> None:
        """The counter's C hook on every block, with the image's code and what each halfword of
        it belongs to (compiler-rt, the harness, the controller)."""
        try:
            from unicorn.unicorn_py3.unicorn import uclib
        except ImportError:
            uclib = None
        handle = getattr(self._uc, "_uch", None)
        if uclib is None or handle is None:
            raise UserError("this unicorn's Python binding does not expose uc_hook_add (unicorn 2.1 does): "
                            "pip install 'unicorn>=2.1,<3'")  # fmt: skip
        base, length, _ = self.image.sections[".text"]
        code = next(d for a, d, _ in self.image.segments if a <= base < a + len(d))
        start = base - next(a for a, d, _ in self.image.segments if a <= base < a + len(d))
        self._code = np.frombuffer(code[start : start + length], dtype=np.uint8).copy()
        kinds = np.zeros((length + 1) // 2, dtype=np.uint8)
        for f in self.image.functions():
            lo, hi = max(0, (f.value - base) // 2), min(len(kinds), (f.value + f.size - base + 1) // 2)
            if f.name.startswith(HARNESS_PREFIX):
                kinds[lo:hi] = _HARNESS
            elif is_library(f.name):
                kinds[lo:hi] = _LIBRARY
        self._kinds = kinds
        c = self._counter = _Counter()
        c.base, c.length = base, length
        c.code, c.kind = self._code.ctypes.data, kinds.ctypes.data
        c.stop = ctypes.cast(uclib.uc_emu_stop, ctypes.c_void_p).value
        self._lib = lib  # the hook's code lives as long as the emulator
        hook = ctypes.c_size_t()
        status = uclib.uc_hook_add(
            handle, ctypes.byref(hook), block_hook, ctypes.cast(lib.onoff_count_block, ctypes.c_void_p),
            ctypes.cast(ctypes.byref(c), ctypes.c_void_p), ctypes.c_uint64(1), ctypes.c_uint64(0),
        )  # fmt: skip
        if status != 0:
            raise UserError(f"unicorn refused the block counter's hook (error {status})")

    @property
    def engine(self):
        """The unicorn engine (a check may hook it)."""
        return self._uc

    @property
    def limit(self) -> int | None:
        return self._counter.limit or None

    @limit.setter
    def limit(self, value: int | None) -> None:
        self._counter.limit = 0 if value is None else max(1, int(value))

    def _word(self, name: str) -> int:
        return struct.unpack("<I", self._uc.mem_read(self.image.symbols[name].value, 4))[0]

    def _on_entry(self, uc, address, size, _):
        from unicorn.arm_const import UC_ARM_REG_SP

        self._entry_sp = uc.reg_read(UC_ARM_REG_SP)

    def _call(self, name: str, arg: int | None = None) -> tuple[int, int, int, int, bool]:
        """Calls a harness function: (r0, instructions, of which compiler-rt's, stack, complete)."""
        from unicorn.arm_const import UC_ARM_REG_LR, UC_ARM_REG_PC, UC_ARM_REG_R0, UC_ARM_REG_SP

        uc, c = self._uc, self._counter
        uc.mem_write(_STACK_TOP - _STACK_SIZE, bytes([_PAINT]) * _STACK_SIZE)
        uc.reg_write(UC_ARM_REG_SP, _STACK_TOP)
        uc.reg_write(UC_ARM_REG_LR, _RETURN | 1)
        uc.reg_write(UC_ARM_REG_R0, 0 if arg is None else arg & 0xFFFFFFFF)
        for i in range(4):
            c.counts[i] = 0
        c.outside, c.stopped, self._entry_sp = 0, 0, _STACK_TOP
        uc.emu_start(self.image.symbols[name].value | 1, _RETURN)
        if c.outside:
            raise UserError(f"{self.image.path}: {c.outside} blocks ran outside the image's .text")
        complete = not c.stopped and uc.reg_read(UC_ARM_REG_PC) & ~1 == _RETURN
        total, library = c.counts[_CONTROLLER] + c.counts[_LIBRARY], c.counts[_LIBRARY]
        stack = bytes(uc.mem_read(_STACK_TOP - _STACK_SIZE, _STACK_SIZE))
        deepest = (_STACK_SIZE - len(stack.lstrip(bytes([_PAINT])))) & ~3
        used = self._entry_sp - (_STACK_TOP - _STACK_SIZE + deepest)
        r0 = struct.unpack("<i", struct.pack("<I", uc.reg_read(UC_ARM_REG_R0)))[0]
        return r0, int(total), int(library), max(0, used), complete

    def init(self) -> StepResult:
        status, n, lib, stack, complete = self._call("harness_init")
        return StepResult(status, 0, 0, 0, 0, 0.0, n, lib, stack, complete)

    def step(self, k: int, y) -> StepResult:
        uc, sym = self._uc, self.image.symbols
        uc.mem_write(sym["harness_have"].value, struct.pack("<i", int(y is not None)))
        if y is not None:
            fmt = "<" + ("f" if self.real_size == 4 else "d") * len(y)
            uc.mem_write(sym["harness_y"].value, struct.pack(fmt, *(float(v) for v in y)))
        status, n, lib, stack, complete = self._call("harness_step", k)

        def read(name: str, fmt: str = "<i") -> int:
            return struct.unpack(fmt, uc.mem_read(sym[name].value, struct.calcsize(fmt)))[0]

        bit, updated, nodes, budget = (read("harness_bit", "<B"), read("harness_updated"),
                                       read("harness_nodes", "<I"), read("harness_budget_hit"))  # fmt: skip
        (gap,) = struct.unpack("<f" if self.real_size == 4 else "<d",
                               uc.mem_read(sym["harness_tail_gap"].value, self.real_size))  # fmt: skip
        return StepResult(status, bit, updated, nodes, budget, gap, n, lib, stack, complete)


def _merge(ranges: list[tuple[int, int]]) -> list[tuple[int, int]]:
    out: list[list[int]] = []
    for lo, hi in sorted(ranges):
        if out and lo <= out[-1][1]:
            out[-1][1] = max(out[-1][1], hi)
        else:
            out.append([lo, hi])
    return [(lo, hi) for lo, hi in out]


# -- runs ----------------------------------------------------------------------------------------


@dataclass
class Run:
    """One closed-loop run on the host: the measurement given at each step (None: none) and
    each step's result."""

    seed: int
    ys: list
    steps: list[StepResult]
    cost: float = math.nan  # ||x(N) - x_d||^2_W, the task's cost (eq. 2)


def closed_loop_runs(controller: HostController, model: DesignModel, measurement_times, seeds) -> list[Run]:
    """The closed loop of the exported controller on the design model, one run a seed: x(0),
    w and v drawn from the plan's noise (``draw_noise``, eq. 1), y = C x + v at the
    measurement times, x <- A x + B u + offset + Bw w (eq. 1) with the input the
    controller applied."""
    from ..sim.plant import DiscretePlant

    plant, measured, runs = DiscretePlant(model), set(int(t) for t in measurement_times), []
    for seed in seeds:
        draws = draw_noise(model, np.random.default_rng([SEED_ROOT, int(seed)]))
        if controller.init() != 0:
            raise UserError("onoff_init refused the export's own plan (its sizes exceed onoff_config.h's)")
        plant.start(draws.x0)
        ys, steps = [], []
        for k in range(model.N):
            y = plant.measured() + draws.v[k] if k in measured else None
            if y is not None and controller.real_size == 4:
                y = np.asarray(y, dtype=np.float32).astype(float)  # what the controller is given
            r = controller.step(k, y)
            if r.status != 0:
                raise UserError(f"the exported controller returned status {r.status} at step {k} (seed {seed})")
            ys.append(None if y is None else [float(v) for v in y])
            steps.append(r)
            plant.hold(k, r.bit, float(draws.w[k][0]))
        cost = float(model.weighted_cost(plant.state() - model.xd))
        runs.append(Run(int(seed), ys, steps, cost))
    return runs


def measure_target(
    folder: Path,
    ident: str,
    model: DesignModel,
    measurement_times,
    update_times,
    *,
    target: str = "cortex-m4f",
    clock: float = 80e6,
    delay: int = 0,
    interim_step: int | None = None,
    host_seeds: int = HOST_SEEDS,
    worst_seeds: int = WORST_SEEDS,
    budget: float | None = EMULATION_BUDGET,
    limit: int | None | str = "deadline",
    fit_steps=(),
    work: Path,
) -> dict:
    """The target figures of the export in ``folder``: each step's worst instructions over the
    runs emulated, its time at ``clock`` and whether it meets its deadline, the stack, RAM and
    ROM. Of ``host_seeds`` runs on this machine, emulated are first each update's
    ``worst_seeds`` of most tail-search nodes, then the rest in seed order until ``budget``
    instructions have been emulated (None: all). ``limit="deadline"`` stops a step at 10
    times its deadline's cycles and the emulation with it (the step's figure is then a lower
    bound, ``complete`` false); None never stops a step. Of the updates ``fit_steps`` that
    overrun, the cost of a tail-search node is measured (``node_fit``, :func:`node_cost`)."""
    require_target_tools()
    spec = TARGETS[target]
    if not (math.isfinite(clock) and clock > 0):
        raise UserError(f"--clock {clock}: must be a positive frequency in Hz")
    image, emulator, runs = _built(folder, ident, model, measurement_times, spec, host_seeds, work)
    updates = [int(t) for t in update_times]
    first: list[int] = []
    for Tu in updates:
        ranked = sorted(runs, key=lambda r: (-r.steps[Tu].nodes, r.seed))
        first += [r.seed for r in ranked[:worst_seeds] if r.seed not in first]
    deadlines = [(1 + delay) * model.Ts if k in updates else model.Ts for k in range(model.N)]
    step_limit = {k: int(10 * d * clock) if limit == "deadline" else limit for k, d in enumerate(deadlines)}
    worst = _Worst()
    for seed in first + [r.seed for r in runs if r.seed not in first]:
        if worst.stopped or (budget is not None and worst.spent >= budget):
            break
        worst.add(seed, *emulate(emulator, runs[seed], step_limit))
    steps = [worst.timing(k, deadlines[k], clock, runs) for k in sorted(worst.steps)]
    special = set(updates) | ({interim_step} if interim_step is not None else set())
    report = {"name": spec.name, "description": spec.description, "clock_hz": clock, "delay": delay}
    report |= {"host_seeds": host_seeds, "worst_node_seeds": first, "interim_step": interim_step}
    report |= {"host": host_summary(runs, updates)}
    report |= _figures(spec, emulator, image, worst, steps, special)
    over = [k for k in fit_steps if k in report["overruns"]]
    if over:
        report["node_fit"] = {str(k): node_cost(emulator, runs, k, step_limit) for k in over}
    return report


def host_summary(runs: list[Run], updates: list[int]) -> dict:
    """The runs on this machine: how many had an update stop at its node budget, the mean
    tail gap of those updates (the tail's cost, eq. 7, less the least bound its search
    left), and the mean cost ||x(N) - x_d||^2_W (eq. 2)."""
    hit = [r.steps[k] for r in runs for k in updates if r.steps[k].budget_hit]
    return {
        "runs": len(runs),
        "budget_hit_runs": sum(any(r.steps[k].budget_hit for k in updates) for r in runs),
        "budget_hit_updates": len(hit),
        "mean_tail_gap": float(np.mean([s.tail_gap for s in hit])) if hit else 0.0,
        "mean_cost": float(np.mean([r.cost for r in runs])),
    }


#: Runs emulated to measure the cost of a tail-search node, spread over the nodes the runs
#: on this machine visit at the update.
FIT_RUNS = 16


def node_cost(emulator: TargetController, runs: list[Run], step: int, step_limit: dict) -> dict:
    """The instructions of the update at ``step`` against the head nodes its tail search
    visits, over :data:`FIT_RUNS` runs spread over the quantiles of their nodes (those that
    finish within ``step_limit``): the least-squares line, and the conservative one the
    node budget is set from, a line above every point: the per-node cost is the steepest
    slope between two points at least a quarter of the nodes' range apart (no less than the
    least-squares slope), the fixed cost the largest intercept of a point at that slope (no
    less than the least-squares intercept: a budget below the nodes measured extrapolates)."""
    ranked = sorted(runs, key=lambda r: (r.steps[step].nodes, r.seed))
    picks = sorted({int(i) for i in np.linspace(0, len(ranked) - 1, min(FIT_RUNS, len(ranked)))})
    points = []
    for i in picks:
        _, steps = emulate(emulator, ranked[i], step_limit)
        if len(steps) > step and steps[step].complete:
            points.append((steps[step].nodes, steps[step].instructions))
    n = np.array([p[0] for p in points], dtype=float)
    ins = np.array([p[1] for p in points], dtype=float)
    out = {"step": step, "points": len(points), "nodes": [int(n.min()), int(n.max())] if points else None}
    if len(set(n.tolist())) < 2:
        if not points or n.max() < 1:
            return out | {"per_node": None, "fixed": None, "least_squares": None}
        per_node = float(ins.max() / n.max())  # one node count: all of its cost per node, none fixed
        return out | {"per_node": per_node, "fixed": 0.0, "least_squares": None}
    slope, intercept = np.polyfit(n, ins, 1)
    span = max(1.0, (n.max() - n.min()) / 4)
    secants = [(ins[j] - ins[i]) / (n[j] - n[i]) for i in range(len(n)) for j in range(len(n)) if n[j] - n[i] >= span]
    per_node = float(max([slope, *secants]))
    fixed = float(max(0.0, intercept, np.max(ins - per_node * n)))  # the worse of the two lines' fixed costs
    return out | {"per_node": per_node, "fixed": fixed, "least_squares": [float(intercept), float(slope)]}


def budget_from_fit(fit: dict, deadline_us: float, clock: float) -> int | None:
    """The most head nodes the update's conservative line allows within its deadline at
    :data:`CPI_BOUND` cycles an instruction (at least 1), None without a fit."""
    if fit.get("per_node") is None:
        return None
    allowed = deadline_us * 1e-6 * clock / CPI_BOUND
    return max(1, int((allowed - fit["fixed"]) // fit["per_node"]))


def _figures(spec: Target, emulator: TargetController, image: Image, worst: _Worst, steps: list, special: set) -> dict:
    """The fields of the report (``export.json``'s ``target``, ``--json``) after its identity."""
    rows = [s for s in steps if s["step"] in special]
    plain = [s for s in steps if s["step"] not in special]
    rom = image.rom()
    return {
        "compiler": f"zig {zig_version()} cc " + " ".join([*spec.cc_flags(), *C_FLAGS]),
        "cycles_per_instruction": [CPI_LOW, CPI_BOUND],
        "ram_bytes": emulator.ram_bytes,
        "rom_bytes": rom["rom_bytes"],
        "rom_library_bytes": rom["library_bytes"],
        "stack_bytes": max([s["stack_bytes"] for s in steps] + [worst.init["stack_bytes"]]),
        "emulated_runs": worst.runs,
        "complete": not worst.stopped,
        "updates": rows,
        "plain": max(plain, key=lambda s: s["instructions"], default=None),
        "plain_range": [min(s["instructions"] for s in plain), max(s["instructions"] for s in plain)]
        if plain
        else None,
        "init": worst.init,
        "wcet_us": {str(s["step"]): s["wcet_us"] for s in rows},
        "instructions": {str(s["step"]): s["instructions"] for s in rows},
        "fits": all(s["fits"] for s in steps),
        "overruns": [s["step"] for s in steps if not s["fits"]],
    }


def _built(folder: Path, ident: str, model: DesignModel, measurement_times, spec: Target, seeds: int, work: Path):
    """The export's target image and its emulator, and its runs of ``seeds`` on this machine."""
    build = len(list(work.glob(f"{ident}-*.elf")))  # a new name each build: dlopen keeps a loaded path's library
    elf = build_image(folder, ident, work / f"{ident}-{build}.elf", spec)
    host = HostController(build_host_library(folder, ident, work / f"lib{ident}_host-{build}.so"), model.n_outputs)
    image = Image.read(elf)
    emulator = TargetController(image, build_counter(work / "libonoff_count.so"))
    if emulator.real_size != host.real_size:
        raise AssertionError("the host's and the target's onoff_real differ")
    return image, emulator, closed_loop_runs(host, model, measurement_times, range(seeds))


class _Worst:
    """The worst of each step over the emulated runs, and what the runs cost."""

    def __init__(self):
        self.steps: dict[int, dict] = {}
        self.counts: dict[int, list[int]] = {}
        self.init = {"instructions": 0, "stack_bytes": 0}
        self.runs, self.spent, self.stopped = 0, 0, False

    def add(self, seed: int, init: StepResult, steps: list[StepResult]) -> None:
        self.runs += 1
        self.spent += init.instructions + sum(r.instructions for r in steps)
        if init.instructions > self.init["instructions"]:
            self.init = {"instructions": init.instructions, "stack_bytes": init.stack}
        for k, r in enumerate(steps):
            w = self.steps.get(k)
            if w is None or r.instructions > w["instructions"]:
                kept = {"stack_bytes": 0, "budget_hit": 0} if w is None else w
                w = self.steps[k] = {"instructions": r.instructions, "library": r.library, "seed": seed,
                                     "nodes": r.nodes, "complete": r.complete, "stack_bytes": kept["stack_bytes"],
                                     "budget_hit": kept["budget_hit"]}  # fmt: skip
            w["stack_bytes"] = max(w["stack_bytes"], r.stack)
            w["budget_hit"] += r.budget_hit
            self.counts.setdefault(k, []).append(r.instructions)
            self.stopped = self.stopped or not r.complete

    def timing(self, k: int, deadline: float, clock: float, runs: list[Run]) -> dict:
        """Step k's worst: instructions, their time at :data:`CPI_LOW` to :data:`CPI_BOUND`
        cycles each, and whether the bound meets ``deadline``."""
        w = self.steps[k]
        n = w["instructions"]
        bound = n * CPI_BOUND / clock
        return {
            "step": k,
            "instructions": n,
            "median_instructions": float(np.median(self.counts[k])),
            "soft_float_share": (w["library"] / n) if n else 0.0,
            "us_low": 1e6 * n * CPI_LOW / clock,
            "wcet_us": 1e6 * bound,
            "deadline_us": 1e6 * deadline,
            "fits": bool(w["complete"] and bound <= deadline),
            "complete": w["complete"],
            "seed": w["seed"],
            "nodes": w["nodes"],
            "host_max_nodes": max(r.steps[k].nodes for r in runs),
            "stack_bytes": w["stack_bytes"],
            "budget_hits": w["budget_hit"],  # runs whose update stopped at its node budget (ONOFF_NODE_BUDGET)
        }


def emulate(
    emulator: TargetController, run: Run, step_limit: dict | None = None
) -> tuple[StepResult, list[StepResult]]:
    """The host's ``run`` replayed on the target (the same measurements): onoff_init's and each
    step's figures; a :class:`UserError` if the target decides otherwise than the host. A step
    stopped at its ``step_limit`` of instructions ends the run there (its figure is then a
    lower bound, ``complete`` false)."""
    step_limit = step_limit or {}
    emulator.limit = None
    init = emulator.init()
    steps = []
    for k, (y, host) in enumerate(zip(run.ys, run.steps, strict=True)):
        emulator.limit = step_limit.get(k)
        r = emulator.step(k, y)
        steps.append(r)
        if not r.complete:
            break
        if (r.status, r.bit, r.updated, r.nodes) != (host.status, host.bit, host.updated, host.nodes):
            raise UserError(
                f"seed {run.seed}, step {k}: the target image decided (status {r.status}, bit {r.bit}, "
                f"{r.nodes} nodes) otherwise than the same C on this machine ({host.status}, {host.bit}, {host.nodes})"
            )
    emulator.limit = None
    return init, steps


def remedies() -> str:
    """The ways out of an update that overruns its deadline."""
    return (
        "--precision single (the M4F's FPU does single precision; double is a library call each operation), "
        "--lut FILE (stored tails instead of a search), a smaller --max-tail or a node budget for the tail "
        "search, or [sensing] delay (the update then has (1 + delay) Ts)"
    )


def overrun_message(report: dict) -> str:
    over = [s for s in report["updates"] + ([report["plain"]] if report["plain"] else []) if not s["fits"]]
    parts = [
        f"step {s['step']}: {'at least ' if not s['complete'] else ''}{s['instructions']:,} instructions, "
        f"{s['wcet_us']:,.0f} us at {CPI_BOUND:g} cycles each > {s['deadline_us']:,.0f} us"
        for s in over
    ]
    mhz = report["clock_hz"] / 1e6
    search = report.get("node_budget_search")
    why = f"; no node budget makes it fit ({search['reason']})" if search and "reason" in search else ""
    return (
        f"--target {report['name']}: the controller does not meet its deadline at {mhz:g} MHz ({'; '.join(parts)})"
        f"{why}; ways out: {remedies()}; or keep it with --allow-overrun"
    )
