"""The planned controller as C99 for a microcontroller (issues 21, 32): the plan's data as C
(``<name>_plan.c``), the sizes, number type and node budget it needs (``onoff_config.h``)
beside the fixed sources of ``csrc/`` (``onoff_controller.[ch]``, ``onoff_tail.[ch]``), a
firmware loop to start from (``example_main.c``), and the figures a firmware engineer asks
for: the RAM of the controller's state (``sizeof`` on this host, and for a 32-bit ABI) and
the ROM of its code and data (``size`` of the host's objects), compiled with
:data:`.tails.C_FLAGS`.

``precision="single"`` writes every number as a float (``onoff_real`` is ``float``, the
constants rounded to float, ``f`` literals): the code then holds no ``double``, as a
Cortex-M4F, whose FPU has single precision only, wants it.

Everything the online controller computes that does not depend on the measurements is
computed here once: the Kalman gains and covariances of the schedule (eqs. 4, 20-21), the
weighted target maps and input columns of each update's tail (eq. 7) and the tail solver's
tables (:func:`.tails.tail_tables`)."""

from __future__ import annotations

import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from onoff_cosim.controller.interim import InterimDecision
from onoff_cosim.controller.kalman import covariance_history, gain
from onoff_cosim.controller.lut import LookupTable, PlanLookupTable, packed_tails, schedule_fingerprint
from onoff_cosim.controller.model import DesignModel
from onoff_cosim.controller.tails import EXACT_TAIL_LENGTH, tail_solver
from onoff_cosim.plant_fmu import locked_folder

from ..errors import UserError
from .tails import C_FLAGS, CSRC, compiler, run_tool, tail_tables

__all__ = [
    "PRECISIONS",
    "ControllerPlan",
    "ExportFigures",
    "c_identifier",
    "config_header",
    "example_main",
    "gate_limits",
    "measure",
    "plan_header",
    "plan_source",
]

#: The sources every export copies as they are.
FIXED_SOURCES = ("onoff_controller.h", "onoff_controller.c", "onoff_tail.h", "onoff_tail.c")

#: ``--precision``: the C number type of the export.
PRECISIONS = ("double", "single")

#: The default gate of a measurement (``[sensing] gate``): innovations beyond this many
#: standard deviations of their predicted spread are rejected.
DEFAULT_GATE = 6.0

#: The modes of an update (``onoff_controller.h``), and what the export says of each.
SOLVE, LEAST_COST, INTERVAL = 0, 1, 2
MODE_NAMES = {SOLVE: "solve", LEAST_COST: "stored, least cost", INTERVAL: "stored, interval of y"}

#: Tails longer than this are stored in a lookup table as 64-bit words at most.
MAX_STORED_TAIL = 64


#: The longest identifier a scenario's name may give (its files add up to 21 characters:
#: ``<name>_controller-fmi2.fmu``, far below a file name's 255 bytes).
MAX_IDENTIFIER = 64

#: What every name of the library and of the FMU's sources begins with (case aside): an
#: identifier that begins so is given :data:`PLAN_PREFIX`, so ``<name>_plan`` and
#: ``<name>_controller`` can never be one of them (``onoff`` -> ``plan_onoff_plan``, not
#: the library's ``onoff_plan``).
LIBRARY_PREFIXES = ("onoff", "fmi")
PLAN_PREFIX = "plan_"


def c_identifier(name: str) -> str:
    """The C identifier of a scenario's name, the stem of the export's plan and FMU names
    (``paper-smsu`` -> ``paper_smsu``): letters with accents lose them (``ü`` -> ``u``),
    other characters beyond ASCII become their code (``λ`` -> ``u3bb``), anything else
    not a letter or digit an underscore, never two in a row nor one leading or trailing
    (which C reserves); a name that would begin with a digit, with nothing, or like the
    library's names (:data:`LIBRARY_PREFIXES`) starts with :data:`PLAN_PREFIX`. Refused
    (:class:`UserError`, naming the scenario) when longer than :data:`MAX_IDENTIFIER`."""
    import unicodedata

    parts = []
    for ch in unicodedata.normalize("NFKD", name):
        if unicodedata.combining(ch):
            continue
        parts.append(ch if ch.isascii() and ch.isalnum() else "_" if ch.isascii() else f"_u{ord(ch):x}_")
    ident = re.sub("_+", "_", "".join(parts)).strip("_")
    if not ident or ident[0].isdigit() or ident.lower().startswith(LIBRARY_PREFIXES):
        ident = PLAN_PREFIX + ident
    if len(ident) > MAX_IDENTIFIER:
        shown = name if len(name) <= 40 else name[:37] + "..."
        raise UserError(
            f"scenario {shown!r}: its name makes a C identifier of {len(ident)} characters, more than the "
            f"{MAX_IDENTIFIER} an export takes (its file and function names); rename the scenario file"
        )
    return ident.strip("_")


@dataclass(frozen=True)
class ControllerPlan:
    """What the exported controller runs: a plan of a design model, with or without its
    lookup table, and the table size of the exact tail solver (``table_bits``)."""

    model: DesignModel
    nominal: np.ndarray
    measurement_times: tuple[int, ...]
    update_times: tuple[int, ...]
    lut: LookupTable | PlanLookupTable | None = None
    table_bits: int = 12
    interim: InterimDecision | None = None
    aims: np.ndarray | None = None  # the hedged updates' shifts of x_d, one row per update (None: none)
    precision: str = "double"  # the C number type: "double" or "single" (float)
    node_budget: int = 0  # head nodes an update's tail solve may visit (0: no bound)
    gate: float = DEFAULT_GATE  # [sensing] gate: innovations beyond gate x their spread are rejected

    def identity(self) -> dict:
        """What the export is for: the plan's fingerprint (design model, nominal sequence,
        times) and times, and the lookup table's fingerprint if it stores the tails."""
        times = " ".join(map(str, self.measurement_times))
        updates = " ".join(map(str, self.update_times))
        fp = schedule_fingerprint(
            self.model, self.nominal, self.measurement_times, self.update_times, self.interim, aims=self.aims
        )
        lut = "" if self.lut is None else self.lut.fingerprint
        return {"fingerprint": fp, "measurement_times": times, "update_times": updates, "lut": lut}

    def token(self) -> str:
        """The controller FMU's instantiation token: the plan's digest with the table's
        fingerprint (:func:`.fmu.instantiation_token`)."""
        from .fmu import instantiation_token

        digest = schedule_fingerprint(
            self.model, self.nominal, self.measurement_times, self.update_times, self.interim, digits=64, aims=self.aims
        )
        return instantiation_token(digest, "" if self.lut is None else self.lut.fingerprint)

    def check(self) -> None:
        """What the C controller cannot hold, as a :class:`UserError` saying what to change."""
        if self.precision not in PRECISIONS:
            raise UserError(f"--precision {self.precision}: must be one of {', '.join(PRECISIONS)}")
        if isinstance(self.node_budget, bool) or int(self.node_budget) != self.node_budget or self.node_budget < 0:
            raise UserError(f"--node-budget {self.node_budget}: must be a whole number >= 0 (0: no bound)")
        if self.node_budget >= 1 << 31:
            raise UserError(f"--node-budget {self.node_budget}: at most {(1 << 31) - 1} (an unsigned long of 32 bits)")
        if not self.gate > 0:
            raise UserError(f"[sensing] gate = {self.gate}: must be > 0 standard deviations (inf: no gate)")
        if len(self.measurement_times) > 127:
            raise UserError(f"the plan measures {len(self.measurement_times)} times; the export holds at most 127")
        for Tu in self.update_times:
            n = self.model.N - Tu
            if self._stored(Tu) is not None:
                if n > MAX_STORED_TAIL:
                    raise UserError(
                        f"the lookup table's tail from {Tu} has {n} inputs; the export stores at most {MAX_STORED_TAIL}"
                    )
            elif n > EXACT_TAIL_LENGTH:
                raise UserError(
                    f"the tail from the update at step {Tu} has {n} inputs; the C controller solves tails of at most "
                    f"{EXACT_TAIL_LENGTH} inputs exactly (longer ones are solved within a gap in Python, so the two "
                    "would not make the same decisions): store its tails with --lut FILE (onoff-cosim lut), or plan "
                    "with later updates"
                )

    def _stored(self, Tu: int):
        """The stored tails of the update at Tu and its mode, or None if it is solved."""
        lut = self.lut
        if lut is None:
            return None
        if isinstance(lut, PlanLookupTable):
            table = next(t for t in lut.tables if t.update_step == Tu)
            return LEAST_COST, table.sequences, None
        if Tu != lut.update_step:
            raise UserError(f"the lookup table stores the update at {lut.update_step}, the plan also updates at {Tu}")
        if lut.allowed is not None:  # a truncated table: the least cost of those it keeps
            return LEAST_COST, lut.sequences[lut.allowed], None
        return INTERVAL, lut.sequences, lut

    def updates(self) -> list[dict]:
        """Each update's data: its mode, target map, input columns and tables or stored tails.
        A hedged update's shift of x_d is baked into its c (r = M xhat + c + L shift)."""
        solver, out = tail_solver(self.model), []
        for i, Tu in enumerate(self.update_times):
            aim = None if self.aims is None or not np.any(self.aims[i]) else self.aims[i]
            if aim is not None and self._stored(Tu) is not None:
                raise UserError(f"the update at {Tu} is hedged; a lookup table stores tails aimed at x_d")
            M, c = solver.target_map(Tu, aim)
            entry = {"step": Tu, "inputs": self.model.N - Tu}
            stored = self._stored(Tu)
            if stored is None:
                G, dirs, lo, hi, m, sums, bmin, bmax, codes, Q = tail_tables(self.model, Tu, self.table_bits)
                entry.update(
                    mode=SOLVE, M=Q @ M, c=Q @ c, G=G, dirs=dirs, lo=lo, hi=hi, m=m, table=(sums, bmin, bmax, codes)
                )
            else:
                mode, sequences, paper = stored
                entry.update(mode=mode, M=M, c=c, G=solver.columns(Tu), tails=packed_tails(sequences))
                if paper is not None:
                    entry.update(breakpoints=paper.breakpoints, interval_tail=paper.index)
            out.append(entry)
        return out

    def filter_data(self) -> tuple[np.ndarray, np.ndarray]:
        """The Kalman gain at each measurement (eq. 4, K = P C'(C P C' + R)^-1, the same
        computation as the online filter's) and P(k/k) at every step (eqs. 20-21)."""
        m = self.model
        history = covariance_history(m, self.measurement_times)
        gains = np.array([gain(history.prior[k], m.C, m.R) for k in self.measurement_times]).reshape(
            -1, m.n_states, m.n_outputs
        )
        return gains, history.posterior

    def prior_covariances(self) -> np.ndarray:
        """P(k/k-1) at every step, eq. (21): what a step whose measurement was missed or
        rejected has (the controller FMU's ``P`` then)."""
        return covariance_history(self.model, self.measurement_times).prior[: self.model.N]


def gate_limits(model: DesignModel, measurement_times, gate: float) -> np.ndarray:
    """The largest innovation |y - C xhat| accepted at each measurement, per output: ``gate``
    standard deviations of its predicted spread sqrt(C P(k/k-1) C' + R) (the prior of eq.
    20); shape (measurements, outputs). The online controller's check is the same."""
    history = covariance_history(model, measurement_times)
    out = np.empty((len(measurement_times), model.n_outputs))
    for j, k in enumerate(measurement_times):
        S = model.C @ history.prior[k] @ model.C.T + model.R
        out[j] = gate * np.sqrt(np.clip(np.diag(S), 0.0, None))
    return out


# -- C text ------------------------------------------------------------------------------------


def _hex(value: float) -> str:
    """A C99 hexadecimal floating constant: the double's exact bits."""
    value = float(value)
    if not np.isfinite(value):
        raise UserError(f"the plan holds a value that is not finite ({value}); the export needs finite numbers")
    return value.hex()


def _hex_single(value: float) -> str:
    """A C99 hexadecimal float constant (``f``): the value rounded to the nearest float."""
    value = float(value)
    if not np.isfinite(value):
        raise UserError(f"the plan holds a value that is not finite ({value}); the export needs finite numbers")
    with np.errstate(over="ignore"):
        single = float(np.float32(value))
    if not np.isfinite(single):
        raise UserError(f"the plan holds {value!r}, beyond the range of a float: export it with --precision double")
    return single.hex() + "f"


def real_format(precision: str):
    """The formatter of ``onoff_real`` constants for a precision."""
    return _hex_single if precision == "single" else _hex


def _real_limit(precision: str) -> float:
    """The largest finite ``onoff_real``: an unbounded gate's limit."""
    return float(np.finfo(np.float32 if precision == "single" else np.float64).max)


def _array(ctype: str, name: str, values, fmt=_hex, per_line: int = 4) -> str:
    flat = [fmt(v) for v in np.asarray(values).ravel()]
    if not flat:
        raise AssertionError(f"{name}: an empty C array")  # the callers pass NULL for empty data
    rows = [", ".join(flat[i : i + per_line]) for i in range(0, len(flat), per_line)]
    return f"static const {ctype} {name}[{len(flat)}] = {{\n    " + ",\n    ".join(rows) + "\n};"


def config_header(plan: ControllerPlan, updates: list[dict]) -> str:
    """``onoff_config.h``: the compile-time sizes of this plan's controller (its RAM), its
    number type ``onoff_real``, its node budget, and ``ONOFF_TAIL_SOLVER``: 0 when every
    update reads stored tails (``--lut``), so the tail solver (eq. 7) is compiled out and
    takes no ROM. In double precision a compile-time check (C99's idiom for a static
    assertion: an array of negative size) that ``double`` is the 64-bit format the plan's
    constants are written in."""
    sizes = config_sizes(plan, updates)
    lines = ["/* The sizes of this plan's controller (written by onoff-cosim export-controller). */"]
    lines += ["#ifndef ONOFF_CONFIG_H", "#define ONOFF_CONFIG_H", "#include <float.h>"]
    lines += [f"#define {k} {v}" for k, v in sizes.items()]
    lines += _real_lines(plan.precision)
    solver = int(any(u["mode"] == SOLVE for u in updates))
    lines += [
        "/* head nodes an update's tail solve may visit; 0: no bound */",
        f"#define ONOFF_NODE_BUDGET {int(plan.node_budget)}ul",
        "/* 1: an update solves its tail; 0: every update reads stored tails, the solver compiled out */",
        f"#define ONOFF_TAIL_SOLVER {solver}",
    ]
    return "\n".join(lines + ["#endif", ""])


def config_sizes(plan: ControllerPlan, updates: list[dict]) -> dict:
    """The compile-time sizes of ``onoff_config.h``."""
    m = plan.model
    solved = [u for u in updates if u["mode"] == SOLVE]
    return {
        "ONOFF_HORIZON": m.N,
        "ONOFF_STATES": m.n_states,
        "ONOFF_OUTPUTS": max(1, m.n_outputs),
        "ONOFF_TAIL_MAX_INPUTS": max([u["inputs"] for u in solved], default=1),
        "ONOFF_TAIL_MAX_STATES": m.n_states,
        "ONOFF_TAIL_MAX_DIRS": max([len(u["dirs"]) for u in solved], default=1),
        "ONOFF_TAIL_MAX_TABLE_BITS": max([u["m"] for u in solved], default=0),
    }


def _real_lines(precision: str) -> list[str]:
    """The number type's lines of ``onoff_config.h``."""
    if precision == "single":
        return [
            "#define ONOFF_PRECISION_SINGLE 1",
            "typedef float onoff_real;",
            "#define ONOFF_R(x) x##f /* a constant of onoff_real */",
            "#define ONOFF_REAL_MAX FLT_MAX",
        ]
    return [
        "#define ONOFF_PRECISION_DOUBLE 1",
        "typedef double onoff_real;",
        "#define ONOFF_R(x) x /* a constant of onoff_real */",
        "#define ONOFF_REAL_MAX DBL_MAX",
        "/* the plan's constants are IEEE 754 binary64: refuse to compile where double is not */",
        "typedef char onoff_double_is_64_bits[(sizeof(double) == 8 && DBL_MANT_DIG == 53) ? 1 : -1];",
    ]


def _update_arrays(j: int, u: dict, tables: dict, real) -> tuple[list[str], str]:
    """One update's arrays and its ``onoff_update`` initialiser (tables shared by content)."""
    p, arrays = f"u{j}", []
    for key in ("M", "c", "G") + (("dirs", "lo", "hi") if u["mode"] == SOLVE else ()):
        arrays.append(_array("onoff_real", f"{p}_{key}", u[key], real))
    solve = "0, 0, 0, 0, 0, 0, 0, 0, 0"
    if u["mode"] == SOLVE:
        sums, bmin, bmax, codes = u["table"]
        key = (u["m"], sums.tobytes(), codes.tobytes())
        if key not in tables:
            t = f"table{len(tables)}"
            tables[key] = t
            arrays += [_array("onoff_real", f"{t}_sums", sums, real), _array("onoff_real", f"{t}_bmin", bmin, real)]
            arrays += [
                _array("onoff_real", f"{t}_bmax", bmax, real),
                _array("uint32_t", f"{t}_codes", codes, lambda v: f"{int(v)}u", 8),
            ]
        t = tables[key]
        solve = f"{len(u['dirs'])}, {p}_dirs, {p}_lo, {p}_hi, {u['m']}, {t}_sums, {t}_bmin, {t}_bmax, {t}_codes"
    stored = "0, 0, 0, 0, 0"
    if u["mode"] != SOLVE:
        arrays.append(_array("uint64_t", f"{p}_tails", u["tails"], lambda v: f"0x{int(v):x}ull"))
        stored = f"{len(u['tails'])}, {p}_tails, 0, 0, 0"
        if u["mode"] == INTERVAL:
            n_int = len(u["interval_tail"])
            bp = f"{p}_breakpoints" if n_int > 1 else "0"
            if n_int > 1:
                arrays.append(_array("onoff_real", bp, u["breakpoints"], real))
            arrays.append(_array("uint16_t", f"{p}_interval_tail", u["interval_tail"], lambda v: str(int(v)), 16))
            stored = f"{len(u['tails'])}, {p}_tails, {n_int}, {bp}, {p}_interval_tail"
    init = f"    {{{u['step']}, {u['inputs']}, {u['mode']}, {p}_M, {p}_c, {p}_G, {solve}, {stored}}}"
    return arrays, init


def _interim_arrays(plan: ControllerPlan, real) -> tuple[list[str], str]:
    """The interim decision's edges and choices, and its fields of ``onoff_plan`` (none: zeros)."""
    d = plan.interim
    if d is None:
        return [], "-1, 0, 0, 0, 0, 0"
    j = plan.measurement_times.index(d.measure_step)
    k = d.choices.shape[1]
    arrays = [_array("unsigned char", "interim_choices", d.choices, lambda v: str(int(v)), 16)]
    edges = "0"
    if len(d.edges):
        arrays.append(_array("onoff_real", "interim_edges", d.edges, real))
        edges = "interim_edges"
    return arrays, f"{j}, {d.first_step}, {k}, {len(d.choices)}, {edges}, interim_choices"


def plan_source(name: str, plan: ControllerPlan, updates: list[dict], description: str) -> str:
    """``<name>_plan.c``: the plan's data, ``const onoff_plan <name>_plan``."""
    m, real = plan.model, real_format(plan.precision)
    gains, covariance = plan.filter_data()
    index = np.full(m.N, -1)
    index[list(plan.measurement_times)] = np.arange(len(plan.measurement_times))
    body = [f"/* {description} */", '#include "onoff_controller.h"', f'#include "{name}_plan.h"', ""]
    body += [_array("onoff_real", n, v, real) for n, v in (("A", m.A), ("B", m.B[:, 0]), ("offset", m.offset))]
    body += [_array("onoff_real", "x0", m.x0, real)]
    body += [_array("unsigned char", "nominal", plan.nominal, lambda v: str(int(v)), 25)]
    body += [_array("signed char", "measurement_index", index, lambda v: str(int(v)), 25)]
    body += [_array("onoff_real", "covariance", covariance, real)]
    C = _array("onoff_real", "C", m.C, real) if m.n_outputs else None
    body += [C] if C else []
    d_y = m.n_outputs and m.output_offset.any()  # y = C x + d_y (eq. 2's affine output), read less d_y
    body += [_array("onoff_real", "output_offset", m.output_offset, real)] if d_y else []
    measured = bool(plan.measurement_times) and m.n_outputs > 0
    if measured:
        body.append(_array("onoff_real", "gains", gains, real))
        limits = np.minimum(gate_limits(m, plan.measurement_times, plan.gate), _real_limit(plan.precision))
        body.append(_array("onoff_real", "gate_limit", limits, real))
    tables, inits = {}, []
    for j, u in enumerate(updates):
        arrays, init = _update_arrays(j, u, tables, real)
        body += arrays
        inits.append(init)
    if inits:
        body.append(f"static const onoff_update updates[{len(inits)}] = {{\n" + ",\n".join(inits) + "\n};")
    lv = ", ".join(real(v) for v in m.levels)
    arrays, interim = _interim_arrays(plan, real)
    body += arrays
    filt = "gains, gate_limit" if measured else "0, 0"
    body.append(
        f"const onoff_plan {name}_plan = {{{m.N}, {m.n_states}, {m.n_outputs}, A, B, offset, {'C' if C else '0'}, "
        f"{{{lv}}}, x0, nominal, measurement_index, {filt}, covariance, "
        f"{len(inits)}, {'updates' if inits else '0'}, {interim}, {'output_offset' if d_y else '0'}}};"
    )
    return "\n".join(body) + "\n"


def plan_header(name: str) -> str:
    guard = f"{name.upper()}_PLAN_H"
    return (
        f'#ifndef {guard}\n#define {guard}\n#include "onoff_controller.h"\n'
        f"/* The plan: onoff_init(&ctl, &{name}_plan), then onoff_step(&ctl, k, have_measurement, y, &bit)\n"
        " * once per control period (example_main.c). */\n"
        f"extern const onoff_plan {name}_plan;\n#endif\n"
    )


def copy_fixed_sources(folder: Path) -> None:
    for source in FIXED_SOURCES:
        shutil.copyfile(CSRC / source, folder / source)


# -- figures -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExportFigures:
    """RAM and ROM of an export on this host: ``sizeof(onoff_controller)`` and ``size`` of
    each object (x86-64 code: a target's is the wcet report's), and the RAM the same struct
    takes under a 32-bit ABI (:func:`struct_bytes`)."""

    ram: int
    objects: dict  # file -> {"text": .., "data": .., "bss": ..}
    ram_32bit: int = 0

    @property
    def rom(self) -> int:
        """Code and constant data (text, with .rodata) plus initialised data, of all objects."""
        return sum(o["text"] + o["data"] for o in self.objects.values())

    def to_json(self) -> dict:
        return {
            "ram_bytes": self.ram,
            "ram_bytes_32bit": self.ram_32bit,
            "rom_bytes": self.rom,
            "figures_for": "host",
            "objects": self.objects,
            "flags": list(C_FLAGS),
        }


#: (size, alignment) of the C types of ``onoff_controller`` under an ABI: LP64 (x86-64,
#: AArch64) and a 32-bit one (AAPCS, the Cortex-M's: pointers and long of 4 bytes, double
#: aligned to 8).
ABIS = {
    "lp64": {"ptr": (8, 8), "long": (8, 8), "int": (4, 4), "uchar": (1, 1), "float": (4, 4), "double": (8, 8)},
    "aapcs": {"ptr": (4, 4), "long": (4, 4), "int": (4, 4), "uchar": (1, 1), "float": (4, 4), "double": (8, 8)},
}


def struct_bytes(sizes: dict, precision: str, abi: str) -> int:
    """``sizeof(onoff_controller)`` under ``abi`` (:data:`ABIS`), laid out as C lays out
    ``onoff_controller.h``'s structs (each field at its alignment, the struct padded to its
    largest); the export checks the LP64 figure against the host compiler's."""
    t = dict(ABIS[abi])
    t["real"] = t["float" if precision == "single" else "double"]
    n, h = sizes["ONOFF_STATES"], sizes["ONOFF_HORIZON"]
    mi, ms = sizes["ONOFF_TAIL_MAX_INPUTS"], sizes["ONOFF_TAIL_MAX_STATES"]
    work = [("real", (mi + 1) * ms), ("real", 2 * mi), ("uchar", mi + 1), ("uchar", mi), ("uchar", mi)]
    work += [("long", 1), ("int", 1), ("real", 1)]
    ctl = [("ptr", 1), ("int", 1), ("real", n), ("real", n), ("uchar", h), ("real", 1), ("int", 1), ("real", 1)]
    ctl += [("int", 1), ("int", 1), ("int", 1), ("real", 1), ("long", 1), ("int", 1), ("real", 1), ("int", 1)]
    ctl += [("int", 1)]

    def layout(fields):
        offset, align = 0, 1
        for kind, count in fields:
            size, a = t[kind] if isinstance(kind, str) else kind
            offset = -(-offset // a) * a + size * count
            align = max(align, a)
        return -(-offset // align) * align, align

    return layout(ctl + [(layout(work), 1)])[0]


def measure(folder: Path, name: str, sizes: dict | None = None, precision: str = "double") -> ExportFigures:
    """Compile the export's C files with :data:`C_FLAGS` (warnings are errors) and measure
    them: ``size`` of each object, and ``sizeof(onoff_controller)`` from a probe program;
    with ``sizes`` (:func:`config_sizes`) also the struct's size for a 32-bit ABI."""
    cc = compiler()
    objects = {}
    with locked_folder("onoff-export-") as tmp:  # swept if this process is killed
        for source in ("onoff_controller.c", "onoff_tail.c", f"{name}_plan.c"):
            obj = Path(tmp) / (source[:-2] + ".o")
            command = [cc, *C_FLAGS, "-c", "-I", str(folder), "-o", str(obj), str(folder / source)]
            run_tool(command, f"compiling {source}")
            objects[source] = _size(obj)
        probe = Path(tmp) / "probe.c"
        probe.write_text(
            '#include <stdio.h>\n#include "onoff_controller.h"\n'
            'int main(void) { printf("%lu %lu\\n", (unsigned long)sizeof(onoff_controller), '
            "(unsigned long)sizeof(void *)); return 0; }\n"
        )
        exe = Path(tmp) / "probe"
        run_tool([cc, *C_FLAGS, "-I", str(folder), "-o", str(exe), str(probe)], "compiling the size probe")
        ram, pointer = map(int, run_tool([str(exe)], "the size probe").split())
        example = Path(tmp) / "example"
        sources = [str(folder / f) for f in ("example_main.c", "onoff_controller.c", "onoff_tail.c", f"{name}_plan.c")]
        if (folder / "example_main.c").exists():
            run_tool([cc, *C_FLAGS, "-I", str(folder), "-o", str(example), *sources], "compiling example_main.c")
    ram32 = 0
    if sizes is not None:
        if pointer == 8 and struct_bytes(sizes, precision, "lp64") != ram:
            raise AssertionError("struct_bytes: the LP64 layout disagrees with this compiler's sizeof")
        ram32 = struct_bytes(sizes, precision, "aapcs")
    return ExportFigures(ram, objects, ram32)


def _size(obj: Path) -> dict:
    """``size`` (Berkeley format) of an object: text (code and .rodata), data, bss."""
    tool = shutil.which("size")
    if tool is None:
        raise UserError("the binutils `size` tool is not on PATH: install binutils to measure the export")
    line = run_tool([tool, str(obj)], f"size {obj.name}").splitlines()[1].split()
    return {"text": int(line[0]), "data": int(line[1]), "bss": int(line[2])}


def example_main(name: str) -> str:
    """``example_main.c``: the firmware loop around the controller (:data:`EXAMPLE_MAIN`),
    its board functions stood in for by the plan's own design model (no noise), so that it
    compiles and runs on any host as it is: one onoff_step a period, the bit applied whatever
    the status (OFF on an error), a resync after periods the firmware missed."""
    return EXAMPLE_MAIN.replace("@NAME@", name)


#: ``example_main.c`` of the plan ``@NAME@``.
EXAMPLE_MAIN = """/* A firmware loop around the exported controller (written by onoff-cosim export-controller).
 * Replace the three board functions with the board's own: here they run the plan's design
 * model without noise, so that the file compiles and runs on any host as it is. */
#include "onoff_controller.h"
#include "@NAME@_plan.h"

#define PLAN @NAME@_plan

static onoff_real plant[ONOFF_STATES]; /* stand-in only: the design model's state */

/* The board's timer: blocks until a control period begins and returns its index, which is
 * later than k if periods went by unserved. */
static int wait_for_period(int k) {
    return k;
}

/* The board's sensor: 1 and the outputs in y if it was read, 0 if it could not be. */
static int read_sensor(onoff_real *y) {
    int o, i;
    for (o = 0; o < PLAN.outputs; o++) {
        y[o] = ONOFF_R(0.0);
        if (PLAN.output_offset) y[o] = PLAN.output_offset[o];
        for (i = 0; i < PLAN.states; i++) y[o] += PLAN.C[o * PLAN.states + i] * plant[i];
    }
    return 1;
}

/* The board's actuator: the input level of bit (0: OFF, 1: ON) from now on. */
static void apply_input(unsigned char bit) {
    onoff_real next[ONOFF_STATES];
    int i, s;
    for (i = 0; i < PLAN.states; i++) {
        next[i] = PLAN.offset[i] + PLAN.B[i] * PLAN.levels[bit];
        for (s = 0; s < PLAN.states; s++) next[i] += PLAN.A[i * PLAN.states + s] * plant[s];
    }
    for (i = 0; i < PLAN.states; i++) plant[i] = next[i];
}

int main(void) {
    static onoff_controller ctl; /* all of the controller's RAM: static, off the stack */
    onoff_real y[ONOFF_OUTPUTS];
    unsigned char bit = 0;
    int k, i, status;
    for (i = 0; i < PLAN.states; i++) plant[i] = PLAN.x0[i];
    if (onoff_init(&ctl, &PLAN) != ONOFF_OK) return 1; /* the plan does not fit onoff_config.h */
    for (k = 0; k < PLAN.horizon; k++) {
        int now = wait_for_period(k), have;
        if (now >= PLAN.horizon) break;
        if (now > k) { /* periods missed: their steps predicted with the planned inputs */
            if (onoff_resync(&ctl, now) != ONOFF_OK) break;
            k = now;
        }
        /* read the sensor only where the plan measures: it is the expensive part */
        have = PLAN.measurement_index[k] >= 0 && read_sensor(y);
        status = onoff_step(&ctl, k, have, y, &bit);
        apply_input(bit); /* 0 (OFF) whenever status != ONOFF_OK */
        if (status != ONOFF_OK) return 2;
        /* ctl.updated, ctl.tail_cost, ctl.nodes, ctl.budget_hit, ctl.tail_gap, ctl.missed and
         * ctl.rejected say what the step did */
    }
    apply_input(0);
    return 0;
}
"""
