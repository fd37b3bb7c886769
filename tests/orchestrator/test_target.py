"""The export on a Cortex-M4F (issue 32): the image zig cross-compiles decides as the Python
controller does when unicorn runs it, its instructions counted by the C block counter are
those unicorn executes one by one, and ``export-controller --target`` reports and refuses."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from onoff_cosim.controller.noise import draw_noise
from onoff_cosim.controller.online import OnlineController
from onoff_cosim.orchestrator.cli.main import main
from onoff_cosim.orchestrator.config.plans import scenario_plan
from onoff_cosim.orchestrator.config.scenario import load_scenario
from onoff_cosim.orchestrator.errors import UserError
from onoff_cosim.orchestrator.export import target as T
from onoff_cosim.orchestrator.export.controller import ControllerPlan
from onoff_cosim.orchestrator.export.package import export_controller
from onoff_cosim.orchestrator.sim.loop import run_closed_loop
from onoff_cosim.orchestrator.sim.observers import RunObserver
from onoff_cosim.orchestrator.sim.plant import DiscretePlant

HAVE_TOOLS = all(importlib.util.find_spec(m) is not None for m in ("ziglang", "unicorn"))
needs_tools = pytest.mark.skipif(not HAVE_TOOLS, reason="needs the [target] extra (ziglang, unicorn)")


@pytest.fixture(scope="module")
def smsu(tmp_path_factory):
    """paper-smsu exported (C only), its target image, host library and block counter built."""
    if not HAVE_TOOLS:
        pytest.skip("needs the [target] extra (ziglang, unicorn)")
    tmp = tmp_path_factory.mktemp("target")
    scenario = load_scenario("paper-smsu")
    p = scenario_plan(scenario, None, seed=0, plan_file=None, cache=False, progress=False)
    plan = ControllerPlan(scenario.model, p.open_loop.bits, p.measurement_times, p.updates.times)
    out = export_controller(tmp / "export", scenario.name, plan, about={"scenario": scenario.name}, fmus=False)
    folder = Path(out["out"])
    elf = T.build_image(folder, out["name"], tmp / "image.elf", T.TARGETS["cortex-m4f"])
    host = T.HostController(T.build_host_library(folder, out["name"], tmp / "host.so"), scenario.model.n_outputs)
    target = T.TargetController(T.Image.read(elf), T.build_counter(tmp / "count.so"))
    return scenario, p, host, target, out


def test_thumb_instruction_lengths():
    """16- and 32-bit Thumb-2 encodings (Arm ARM A5.1): movs r0, #1 (0x2001), bl (0xf000 0xf800),
    vadd.f32 s0, s0, s1 (0xee30 0x0a20), bx lr (0x4770)."""
    code = bytes.fromhex("0120" + "00f000f8" + "30ee200a" + "7047")
    assert T.thumb_instructions(code) == 4
    assert T.thumb_instructions(code[:2]) == 1


@pytest.mark.target
@needs_tools
@pytest.mark.parametrize("seed", range(3))
def test_the_emulated_image_decides_as_the_python_controller(smsu, seed):
    """A closed-loop run's measurements given to the emulated Cortex-M4F image: its bits are
    OnlineController's on the same draws (an independent implementation), and the host's."""
    scenario, p, host, target, _ = smsu
    model = scenario.model
    (run,) = T.closed_loop_runs(host, model, p.measurement_times, [seed])
    init, steps = T.emulate(target, run)
    python = OnlineController(model, p.open_loop.bits, p.measurement_times, p.updates.times)
    draws = draw_noise(model, np.random.default_rng([T.SEED_ROOT, seed]))
    reference = run_closed_loop(DiscretePlant(model), python, draws, RunObserver())
    assert [s.bit for s in steps] == [s.bit for s in reference.steps]
    assert [s.bit for s in steps] == [s.bit for s in run.steps]
    assert [k for k, s in enumerate(steps) if s.updated] == list(p.updates.times)
    assert init.status == 0 and all(s.status == 0 and s.complete for s in steps)
    assert all(s.instructions > 0 and 0 < s.library < s.instructions for s in steps)
    assert 0 < max(s.stack for s in steps) < 4096


@pytest.mark.target
@needs_tools
def test_the_block_counter_counts_the_instructions_unicorn_executes(smsu):
    """The C block counter's total over a run equals the instructions of every block unicorn
    ran, decoded by capstone (another decoder) and summed in Python outside the harness; and
    unicorn's per-instruction hook sees as many, less those of IT blocks whose condition failed
    (on the M4 they still take their cycle; the hook does not report them), at most 4 an IT."""
    capstone = pytest.importorskip("capstone")
    from unicorn import UC_HOOK_BLOCK, UC_HOOK_CODE

    scenario, p, host, target, _ = smsu
    (run,) = T.closed_loop_runs(host, scenario.model, p.measurement_times, [0])
    harness = [(f.value, f.value + f.size) for f in target.image.functions() if f.name.startswith("harness_")]
    ours = lambda address: not any(lo <= address < hi for lo, hi in harness)  # noqa: E731
    blocks, executed, its = {}, [0], [0]
    engine = target.engine

    def block(uc, address, size, _):
        blocks[address, size] = blocks.get((address, size), 0) + 1

    def each(uc, address, size, _):
        if ours(address):
            executed[0] += 1
            word = int.from_bytes(uc.mem_read(address, 2), "little")
            its[0] += size == 2 and word >> 8 == 0xBF and word & 0xF != 0  # IT (not a hint: mask 0)

    hooks = [engine.hook_add(UC_HOOK_BLOCK, block), engine.hook_add(UC_HOOK_CODE, each)]
    engine.ctl_flush_tb()  # blocks translated before the hooks were added would not call them
    try:
        init, steps = T.emulate(target, run)
    finally:
        for h in hooks:
            engine.hook_del(h)
    counted = init.instructions + sum(s.instructions for s in steps)
    md = capstone.Cs(capstone.CS_ARCH_ARM, capstone.CS_MODE_THUMB | capstone.CS_MODE_MCLASS)
    decoded = sum(
        hits * len(list(md.disasm(bytes(engine.mem_read(a, size)), a))) for (a, size), hits in blocks.items() if ours(a)
    )
    assert counted == decoded
    assert executed[0] <= counted <= executed[0] + 4 * its[0]
    assert its[0] > 0  # compiler-rt's soft float has IT blocks: the bound is not trivially met


@pytest.mark.target
@needs_tools
def test_the_target_ram_is_the_m4_sizeof(smsu):
    """sizeof(onoff_controller) compiled for the target equals the export's own reading of the
    struct laid out for a 32-bit ABI (:func:`.export.controller.struct_bytes`, AAPCS rules in
    Python, no compiler), and differs from the host's LP64 sizeof: 496 B against 520 B for
    paper-smsu (456 B before the state gained `corrected`, `rejected`, `budget_hit` and
    `tail_gap`, as another harness measured it)."""
    *_, target, out = smsu
    assert target.ram_bytes == out["ram_bytes_32bit"] == 496
    assert out["ram_bytes"] == 520


@pytest.mark.slow
@pytest.mark.target
@needs_tools
def test_export_controller_target_refuses_an_overrun_and_keeps_it_when_allowed(tmp_path, capsys):
    """paper-smsu's double update (some 8,500 instructions, 85 % soft float) cannot meet 100 us
    at 2 cycles an instruction at 80 MHz: refused, exit 2, nothing written, the remedies named;
    with --allow-overrun the figures are in the JSON and in export.json."""
    out = tmp_path / "export"
    args = ["export-controller", "paper-smsu", "--out", str(out), "--no-fmu", "--target", "cortex-m4f"]
    assert main([*args, "--wcet-seeds", "5"]) == 2
    err = capsys.readouterr().err
    for way in ("--precision single", "--lut", "--max-tail", "[sensing] delay", "--allow-overrun"):
        assert way in err
    assert not out.exists()
    assert main([*args, "--wcet-seeds", "5", "--allow-overrun", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    t = summary["target"]
    assert set(t["wcet_us"]) == set(t["instructions"]) == {"16"}
    assert t["wcet_us"]["16"] == pytest.approx(t["instructions"]["16"] * 2 / 80e6 * 1e6)
    assert t["instructions"]["16"] > 5000 and not t["fits"] and t["overruns"] == [16]
    assert t["ram_bytes"] == 496 and t["rom_bytes"] > t["rom_library_bytes"] > 0 and t["stack_bytes"] > 0
    manifest = json.loads((out / "export.json").read_text())
    assert manifest["complete"] and manifest["target"] == t
    assert "export.json" not in manifest["generated"]


def _export(tmp: Path, name: str, **kw) -> tuple:
    scenario = load_scenario(name)
    p = scenario_plan(scenario, None, seed=0, plan_file=None, cache=False, progress=False)
    plan = ControllerPlan(scenario.model, p.open_loop.bits, p.measurement_times, p.updates.times, **kw)
    out = export_controller(tmp / name, scenario.name, plan, about={"scenario": scenario.name}, fmus=False)
    return scenario, p, Path(out["out"]), out


def _native_single_run(folder: Path, ident: str, tmp: Path, ys: list) -> list[int]:
    """The export's own C compiled for this machine without the harness (its onoff_init and
    onoff_step called through ctypes on an opaque buffer), given ``ys`` as float: the bits."""
    import ctypes

    from onoff_cosim.orchestrator.export.tails import C_FLAGS, compiler, run_tool

    lib = tmp / f"lib{ident}_native.so"
    sources = [str(folder / f) for f in ("onoff_controller.c", "onoff_tail.c", f"{ident}_plan.c")]
    run_tool([compiler(), *C_FLAGS, "-shared", "-fPIC", "-o", str(lib), *sources], "native build")
    c = ctypes.CDLL(str(lib))
    ctl = ctypes.create_string_buffer(1 << 16)  # larger than any onoff_controller
    c.onoff_step.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
    assert c.onoff_init(ctl, ctypes.cast(getattr(c, f"{ident}_plan"), ctypes.c_void_p)) == 0
    bits, bit = [], ctypes.c_ubyte()
    for k, y in enumerate(ys):
        buf = (ctypes.c_float * max(1, len(y or [0])))(*(y or [0.0]))
        assert c.onoff_step(ctl, k, int(y is not None), buf, ctypes.byref(bit)) == 0
        bits.append(bit.value)
    return bits


@pytest.mark.slow
@pytest.mark.target
@needs_tools
def test_a_single_precision_export_runs_on_the_fpu_and_decides_as_the_native_build(tmp_path):
    """paper-tmtu-high in single precision, hard float (-mcpu=cortex_m4+vfp4d16sp): the image
    links no compiler-rt (no __aeabi_f*/__addsf3: 0 bytes of library, 0 % of the instructions
    inside it), its code holds VFP single-precision instructions (capstone: vadd/vmul .f32),
    and on 3 seeds its bits are those of the same C compiled natively and called without the
    harness."""
    capstone = pytest.importorskip("capstone")
    scenario, p, folder, out = _export(tmp_path, "paper-tmtu-high", precision="single")
    ident = out["name"]
    image = T.Image.read(T.build_image(folder, ident, tmp_path / "single.elf", T.TARGETS["cortex-m4f"]))
    assert image.rom()["library_bytes"] == 0 and not any(T.is_library(f.name) for f in image.functions())
    base, length, _ = image.sections[".text"]
    code = next(d[base - a : base - a + length] for a, d, _ in image.segments if a <= base < a + len(d))
    md = capstone.Cs(capstone.CS_ARCH_ARM, capstone.CS_MODE_THUMB | capstone.CS_MODE_MCLASS)
    md.skipdata = True  # past the literal pools
    ops = [f"{i.mnemonic} {i.op_str}" for i in md.disasm(code, base)]
    assert sum(o.startswith(("vadd.f32", "vmul.f32", "vmla.f32", "vfma.f32")) for o in ops) >= 10
    assert not any(o.startswith(("vadd.f64", "vmul.f64")) for o in ops)
    host = T.HostController(T.build_host_library(folder, ident, tmp_path / "host.so"), scenario.model.n_outputs)
    target = T.TargetController(image, T.build_counter(tmp_path / "count.so"))
    assert host.real_size == target.real_size == 4
    for run in T.closed_loop_runs(host, scenario.model, p.measurement_times, range(3)):
        _, steps = T.emulate(target, run)
        assert all(s.complete and s.library == 0 for s in steps)
        assert [s.bit for s in steps] == _native_single_run(folder, ident, tmp_path, run.ys)


@pytest.mark.slow
@pytest.mark.target
@needs_tools
def test_a_lookup_table_export_links_no_tail_solver(tmp_path):
    """paper-smsu with the paper's table (every update reads stored tails): onoff_config.h
    compiles the solver out (ONOFF_TAIL_SOLVER 0), so the image has no onoff_tail_solve and
    its ROM is smaller by at least that function than the same export with the solver in; the
    image decides as the Python controller with the table on a seed."""
    from onoff_cosim.controller.lut import build_lookup_table

    scenario = load_scenario("paper-smsu")
    p = scenario_plan(scenario, None, seed=0, plan_file=None, cache=False, progress=False)
    Tl, Tu = p.measurement_times[0], p.updates.times[-1]
    lut = build_lookup_table(scenario.model, p.open_loop.bits, Tl, Tu, samples=200, seed=0)
    plan = ControllerPlan(scenario.model, p.open_loop.bits, p.measurement_times, (Tu,), lut, precision="single")
    out = export_controller(tmp_path / "lut", scenario.name, plan, about={}, fmus=False)
    folder, ident = Path(out["out"]), out["name"]
    config = (folder / "onoff_config.h").read_text()
    assert "#define ONOFF_TAIL_SOLVER 0" in config
    spec = T.TARGETS["cortex-m4f"]
    without = T.Image.read(T.build_image(folder, ident, tmp_path / "without.elf", spec))
    (folder / "onoff_config.h").write_text(config.replace("ONOFF_TAIL_SOLVER 0", "ONOFF_TAIL_SOLVER 1"))
    with_solver = T.Image.read(T.build_image(folder, ident, tmp_path / "with.elf", spec))
    (folder / "onoff_config.h").write_text(config)
    assert "onoff_tail_solve" not in without.symbols
    solver = with_solver.symbols["onoff_tail_solve"].size
    assert solver > 500 and with_solver.rom()["rom_bytes"] - without.rom()["rom_bytes"] >= solver
    host = T.HostController(T.build_host_library(folder, ident, tmp_path / "host.so"), scenario.model.n_outputs)
    target = T.TargetController(without, T.build_counter(tmp_path / "count.so"))
    (run,) = T.closed_loop_runs(host, scenario.model, p.measurement_times, [1])
    _, steps = T.emulate(target, run)
    python = OnlineController(scenario.model, p.open_loop.bits, p.measurement_times, (Tu,), lut=lut)
    draws = draw_noise(scenario.model, np.random.default_rng([T.SEED_ROOT, 1]))
    reference = run_closed_loop(DiscretePlant(scenario.model), python, draws, RunObserver())
    assert [s.bit for s in steps] == [s.bit for s in reference.steps]


@pytest.mark.slow
@pytest.mark.target
@needs_tools
def test_the_node_budget_is_set_from_the_deadline(tmp_path, capsys):
    """paper-tmtu-high with --max-tail 4 in single precision: its update at 17 searches 13-55
    head nodes of some 900 instructions each (about 50,000 at worst), beyond 100 us at 400 MHz
    (20,000 instructions at 2 cycles each). With --target and no --node-budget the export gets
    a budget below the nodes the search needs (so it binds: runs hit it, the cost rises), set
    from the measured line and re-measured to fit; export.json and onoff_config.h hold it."""
    out = tmp_path / "export"
    args = ["export-controller", "paper-tmtu-high", "--out", str(out), "--no-fmu", "--max-tail", "4"]
    args += ["--precision", "single", "--target", "cortex-m4f", "--clock", "4e8", "--wcet-seeds", "200", "--json"]
    assert main(args) == 0
    t = json.loads(capsys.readouterr().out)["target"]
    b = t["node_budget_search"]
    fit = b["fits"]["17"]
    assert fit["points"] >= 8 and fit["per_node"] >= fit["least_squares"][1] > 0
    unbounded = next(s for s in b["unbounded_updates"] if s["step"] == 17)
    assert not unbounded["fits"] and t["fits"]
    assert 1 <= b["budget"] < unbounded["host_max_nodes"]
    assert 0 < b["budget_hit_runs"] <= b["host_runs"] == 200 and b["mean_tail_gap"] > 0
    row = next(s for s in t["updates"] if s["step"] == 17)
    assert row["wcet_us"] <= 100 and row["instructions"] < unbounded["instructions"]
    manifest = json.loads((out / "export.json").read_text())
    assert manifest["node_budget"] == b["budget"] and manifest["target"] == t
    assert f"#define ONOFF_NODE_BUDGET {b['budget']}ul" in (out / "onoff_config.h").read_text()


def test_node_budget_auto_needs_a_target(tmp_path, capsys):
    """--node-budget auto sets the budget from the target's deadline: without --target, refused."""
    out = tmp_path / "export"
    assert main(["export-controller", "paper-smsu", "--out", str(out), "--node-budget", "auto"]) == 2
    assert "--node-budget auto" in capsys.readouterr().err and not out.exists()


def test_the_missing_extra_is_named(tmp_path, capsys, monkeypatch):
    """Without ziglang or unicorn, --target names the extra to install (exit 2, nothing written)."""
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "ziglang" else real(name, *a))
    out = tmp_path / "export"
    assert main(["export-controller", "paper-smsu", "--out", str(out), "--target", "cortex-m4f"]) == 2
    assert "pip install 'onoff-cosim[target]'" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(UserError, match="ziglang"):
        T.require_target_tools()
