"""Section V studies: Monte Carlo campaigns (executors, resume), brute force, lookup table, energy, nominal choice."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from onoff_cosim.controller.closed_loop import choose_nominal_sequence, closed_loop_schedule
from onoff_cosim.controller.lut import LookupTable, build_lookup_table, estimate_from_measurement
from onoff_cosim.controller.noise import draw_noise
from onoff_cosim.controller.objective import reduced_objective
from onoff_cosim.controller.online import closed_loop
from onoff_cosim.controller.openloop import open_loop_from_bits, open_loop_plan
from onoff_cosim.controller.tails import solve_tails
from onoff_cosim.orchestrator.campaign.runner import run_campaign
from onoff_cosim.orchestrator.campaign.studies import bruteforce, energy_tradeoff
from onoff_cosim.orchestrator.cli.main import main
from onoff_cosim.orchestrator.errors import UserError


def _same(a, b):
    for key in a.rows:
        np.testing.assert_array_equal(a.rows[key], b.rows[key], err_msg=key)


def test_campaign_identical_across_executors(tmp_path):
    serial = run_campaign("paper-smsu", samples=120, seed=3, out_dir=tmp_path / "s", progress=False)
    procs = run_campaign("paper-smsu", samples=120, seed=3, out_dir=tmp_path / "p", workers=2, progress=False)
    _same(serial, procs)
    assert serial.summary()["ip_solved"] == 120 and (tmp_path / "s" / "samples.parquet").is_file()


@pytest.mark.dask
def test_campaign_on_a_local_dask_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    serial = run_campaign("paper-smsu", samples=60, seed=5, plant="discrete", out_dir=tmp_path / "s", progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        remote = run_campaign(
            "paper-smsu",
            samples=60,
            seed=5,
            plant="discrete",
            out_dir=tmp_path / "d",
            dask_address=cl.scheduler_address,
            progress=False,
        )
    _same(serial, remote)


def test_interrupted_campaign_resumes(tmp_path):
    full = run_campaign("paper-smsu", samples=130, seed=8, plant="discrete", out_dir=tmp_path / "a", progress=False)
    part = tmp_path / "b"
    run_campaign("paper-smsu", samples=130, seed=8, plant="discrete", out_dir=part, progress=False)
    chunks = sorted((part / "chunks").glob("*.npz"))
    chunks[-1].unlink()  # as if stopped before the last chunk was saved
    (part / "samples.parquet").unlink()
    with pytest.raises(UserError, match="pass --resume"):
        run_campaign("paper-smsu", samples=130, seed=8, plant="discrete", out_dir=part, progress=False)
    with pytest.raises(UserError, match="other settings"):
        run_campaign("paper-smsu", samples=130, seed=9, plant="discrete", out_dir=part, progress=False, resume=True)
    resumed = run_campaign(
        "paper-smsu", samples=130, seed=8, plant="discrete", out_dir=part, progress=False, resume=True
    )
    _same(full, resumed)


def test_montecarlo_cli_json(tmp_path, capsys):
    code = main(
        [
            "montecarlo",
            "paper-smsu",
            "--samples",
            "40",
            "--seed",
            "1",
            "--out",
            str(tmp_path / "mc"),
            "--quiet",
            "--json",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert set(out) >= {
        "scenario",
        "samples",
        "seed",
        "plant",
        "mean_cost",
        "stderr",
        "open_loop_mean_cost",
        "reduced_cost",
        "tail_residual_mean",
        "ip_solved",
        "wall_s",
    }
    assert out["samples"] == 40 and out["plant"] == "fmu" and out["ip_solved"] == 40
    assert (tmp_path / "mc" / "summary.json").is_file()


@pytest.mark.parametrize(
    ("scenario", "times", "updates", "paper"),
    [("open", (), (), 697.9), ("smsu", (16,), (16,), 404.1), ("tmsu", (16, 17), (17,), 350.3)],
)
def test_monte_carlo_within_the_papers_statistical_error(leg, scenario, times, updates, paper):
    """Table I's Monte Carlo column, on 4000 samples of the design model (3 standard errors)."""
    bits = open_loop_plan(leg).bits
    res = closed_loop(leg, bits, times, updates, draw_noise(leg, np.random.default_rng(77), 4000))
    se = res.cost.std(ddof=1) / np.sqrt(len(res.cost))
    assert abs(res.cost.mean() - paper) < 3 * se + 0.01 * paper


def test_bruteforce_counts_and_consistency(leg):
    bf = bruteforce(leg, 1, samples=200, seed=2)
    assert len(bf.grid) == 25 * 26 // 2 and bf.ip_solved == 325 * 200 + 1
    (t,), (u,) = bf.best
    # the paper's finding: measuring late leaves too few inputs; the best measurement is mid-horizon
    assert 12 <= t <= 19 and t <= u <= t + 3
    again = closed_loop(leg, open_loop_plan(leg).bits, (t,), (u,), draw_noise(leg, np.random.default_rng(2), 200))
    assert again.cost.mean() == pytest.approx(bf.best_mean, rel=1e-12)


def test_bruteforce_cli(capsys):
    assert main(["bruteforce", "paper-smsu", "--samples", "50", "--check-samples", "20000", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ip_solved"] == 325 * 50 + 1 and "grid" not in out
    check = out["check"]
    assert check["reference"]["times_measure"] == [16] and check["reference"]["times_update"] == [16]
    # Fig. 6 on 50 draws picks its best partly by chance; on 20,000 fresh paired draws none of the
    # grid's five best beats the paper's point (16, 16) significantly (40,000 here: 16 is best by 9-18)
    assert not check["best"]["significantly_better"] and len(check["points"]) >= 2
    assert main(["bruteforce", "paper-smsu", "--check-samples", "1"]) == 2


@pytest.fixture(scope="module")
def lut_16_19(leg):
    model = leg
    bits = open_loop_plan(model).bits
    return model, bits, build_lookup_table(model, bits, 16, 19, samples=1000, seed=0)


def test_lookup_table_selects_the_optimum(lut_16_19, rng):
    model, bits, lut = lut_16_19
    assert 5 <= len(lut.sequences) <= 64 and lut.n_bits == 6
    assert lut.coverage()[-1] == pytest.approx(1.0)
    assert np.all(np.diff(lut.breakpoints) > 0)
    # fresh measurements from their law: the stored interval gives the exact optimum almost always
    from onoff_cosim.controller.kalman import covariance_history
    from onoff_cosim.controller.openloop import nominal_trajectory

    mu = nominal_trajectory(model, bits)[16][0]
    sd = np.sqrt(covariance_history(model).prior[16][0, 0] + model.R[0, 0])
    ys = rng.normal(mu, sd, 5000)
    exact = solve_tails(model, estimate_from_measurement(model, bits, 16, 19, ys), 19).bits
    chosen = np.array([lut.select(y) for y in ys])
    assert np.mean(np.all(exact == chosen, axis=1)) > 0.99


def test_lookup_table_json_roundtrip_and_truncation(lut_16_19):
    model, bits, lut = lut_16_19
    again = LookupTable.from_json(json.loads(json.dumps(lut.to_json())))
    assert np.array_equal(again.sequences, lut.sequences) and np.array_equal(again.breakpoints, lut.breakpoints)
    small = lut.truncated(4)
    assert len(small.allowed) == 4
    x = estimate_from_measurement(model, bits, 16, 19, [0.12])[0]
    b, _ = small.lookup(model, x, 19)
    assert any(np.array_equal(b, lut.sequences[i]) for i in small.allowed)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_c_header_compiles_and_agrees(lut_16_19, tmp_path):
    """The microcontroller header, compiled with gcc, selects the same sequences as Python."""
    _, _, lut = lut_16_19
    (tmp_path / "onoff_lut.h").write_text(lut.to_c_header())
    ys = np.linspace(lut.y_range[0] - 0.01, lut.y_range[1] + 0.01, 101)
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include <stdlib.h>\n#include "onoff_lut.h"\n'
        "int main(int argc, char **argv) {\n"
        "  for (int a = 1; a < argc; a++) {\n"
        "    float y = strtof(argv[a], NULL); int j = 0;\n"
        "    while (j < ONOFF_LUT_INTERVALS - 1 && !(y < onoff_lut_breakpoints[j])) j++;\n"
        '    printf("%u\\n", (unsigned)onoff_lut_sequences[onoff_lut_interval_sequence[j]]);\n'
        "  }\n  return 0;\n}\n"
    )
    subprocess.run(
        ["gcc", "-std=c99", "-Wall", "-Werror", "-o", str(tmp_path / "lut"), str(tmp_path / "main.c")],
        check=True,
        cwd=tmp_path,
    )
    out = subprocess.run(
        [str(tmp_path / "lut")] + [f"{y:.9g}" for y in ys], capture_output=True, text=True, check=True
    ).stdout.split()
    py = [int(sum(int(b) << i for i, b in enumerate(lut.select(np.float32(y))))) for y in ys]
    assert [int(v) for v in out] == py


def test_run_with_lookup_table(tmp_path, capsys):
    table = str(tmp_path / "t.json")
    assert main(["lut", "--measure", "16", "--update", "19", "--out", table, "--samples", "300", "--json"]) == 0
    capsys.readouterr()
    assert (tmp_path / "t.h").is_file()
    assert main(["run", "--lut", str(tmp_path / "t.json"), "--rrd", str(tmp_path / "r.rrd"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["update_times"] == [19] and out["ip_solved"] == 0  # no online integer program
    assert main(["run", "paper-tmsu-high", "--lut", str(tmp_path / "t.json"), "--rrd", str(tmp_path / "x.rrd")]) == 2
    err = capsys.readouterr().err
    assert "a one-measurement table, and paper-tmsu-high measures at [17, 23]" in err


def test_a_plan_with_two_measurements_gets_a_table_per_update(tmp_path, capsys):
    """A one-measurement table dropped what the first of two measurements said (issue 22: a
    DC-motor table for 24 ignored 13, cost 6.1 against 2.33). Now each update of the plan has
    its own table of stored tails, keyed by the measurements before it; run --lut refuses
    tables of another plan; --measure/--update, which do not apply, are refused."""
    table = tmp_path / "t.json"
    assert main(["lut", "paper-tmtu-high", "--samples", "300", "--out", str(table), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["measurement_times"] == [17, 23] and [t["update_step"] for t in out["tables"]] == [17, 23]
    assert [t["measured_before"] for t in out["tables"]] == [[17], [17, 23]]
    assert all(0.9 < t["coverage"] <= 1.0 for t in out["tables"]) and (tmp_path / "t.h").is_file()
    assert main(["run", "paper-tmtu-high", "--plant", "discrete", "--lut", str(table), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ip_solved"] == 0
    assert main(["run", "paper-tmsu-high", "--lut", str(table), "--rrd", str(tmp_path / "x.rrd")]) == 2
    assert "the tables are for measurements at [17, 23] and updates at [17, 23]" in capsys.readouterr().err
    code = main(["lut", "paper-tmsu", "--measure", "18", "--update", "24", "--out", str(tmp_path / "u.json")])
    assert code == 2 and "leave out --measure and --update" in capsys.readouterr().err
    assert not (tmp_path / "u.json").exists()


def test_a_plans_tables_make_the_online_decisions_wherever_they_store_the_optimum():
    """On paper-tmtu-high (measure at 17 and 23, update at both), 200 runs of the design
    model: wherever every update's exact optimum is among the stored tails, the table's run
    applies the same bits as the online solves; how often that holds is what `lut` reports
    as coverage (within Monte Carlo error)."""
    from onoff_cosim.controller.lut import build_plan_table
    from onoff_cosim.controller.online import OnlineController
    from onoff_cosim.orchestrator.config.plans import scenario_plan
    from onoff_cosim.orchestrator.config.scenario import load_scenario

    scenario = load_scenario("paper-tmtu-high")
    model, p = scenario.model, scenario_plan(scenario)
    times, updates = p.measurement_times, p.updates.times
    lut = build_plan_table(model, p.open_loop.bits, times, updates, samples=1000, seed=3)
    exact = OnlineController(model, p.open_loop.bits, times, updates)
    stored = OnlineController(model, p.open_loop.bits, times, updates, lut=lut)
    covered = 0
    for seed in range(200):
        d = draw_noise(model, np.random.default_rng([seed, 99]))
        online, tails = _design_run(model, exact, d)
        table_bits, _ = _design_run(model, stored, d)
        hit = all(t.stores(tails[t.update_step][None, :])[0] for t in lut.tables)
        covered += hit
        if hit:
            assert np.array_equal(online, table_bits), seed
    coverage = float(np.prod([t.coverage for t in lut.tables]))
    assert covered >= 180 and abs(covered / 200 - coverage) < 0.05, (covered, coverage)


def test_a_plans_c_header_compiles_and_chooses_as_python(tmp_path):
    """The header of a plan's tables, compiled with gcc, picks the same stored tail as Python
    for the same (float-rounded) arrays, at both updates of paper-tmtu-high."""
    from onoff_cosim.controller.lut import build_plan_table
    from onoff_cosim.controller.tails import tail_solver
    from onoff_cosim.orchestrator.config.plans import scenario_plan
    from onoff_cosim.orchestrator.config.scenario import load_scenario

    scenario = load_scenario("paper-tmtu-high")
    model, p = scenario.model, scenario_plan(scenario)
    lut = build_plan_table(model, p.open_loop.bits, p.measurement_times, p.updates.times, samples=300)
    (tmp_path / "onoff_lut.h").write_text(lut.to_c_header(model))
    body = "".join(
        f"  if (j == {j}) {{ n = ONOFF_LUT_{j}_SEQUENCES; bits = ONOFF_LUT_{j}_BITS; seq = onoff_lut_{j}_sequences;"
        f" G = &onoff_lut_{j}_G[0][0]; M = &onoff_lut_{j}_M[0][0]; c = onoff_lut_{j}_c; }}\n"
        for j in range(len(lut.tables))
    )
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include <stdlib.h>\n#include "onoff_lut.h"\n#define S ONOFF_LUT_STATES\n'
        "int main(int argc, char **argv) {\n  int j = atoi(argv[1]), n = 0, bits = 0; const uint64_t *seq = 0;\n"
        "  const float *G = 0, *M = 0, *c = 0; double x[S], r[S];\n"
        + body
        + "  for (int i = 0; i < S; i++) x[i] = strtod(argv[2 + i], NULL);\n"
        "  for (int k = 0; k < S; k++) { r[k] = c[k]; for (int i = 0; i < S; i++) r[k] += M[k * S + i] * x[i]; }\n"
        "  int best = 0; double least = 1e300;\n"
        "  for (int s = 0; s < n; s++) { double cost = 0;\n"
        "    for (int k = 0; k < S; k++) { double e = -r[k];\n"
        "      for (int i = 0; i < bits; i++) if ((seq[s] >> i) & 1) e += G[i * S + k];\n"
        "      cost += e * e; }\n"
        "    if (cost < least) { least = cost; best = s; } }\n"
        '  printf("%d\\n", best);\n  return 0;\n}\n'
    )
    exe = tmp_path / "choose"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-o", str(exe), str(tmp_path / "main.c")], check=True)
    solver, rng = tail_solver(model), np.random.default_rng(5)
    for j, table in enumerate(lut.tables):
        M, c = (np.float32(a).astype(float) for a in solver.target_map(table.update_step))
        G = np.float32(solver.columns(table.update_step)).astype(float)
        for x in model.x0 + rng.normal(scale=[0.02, 30.0], size=(20, model.n_states)):
            want = int(np.argmin(np.sum((table.sequences @ G - (M @ x + c)) ** 2, axis=1)))
            got = subprocess.run([str(exe), str(j), *[f"{v:.17g}" for v in x]], capture_output=True, text=True)
            assert int(got.stdout) == want, (j, x)


def _design_run(model, ctrl, d):
    """One closed loop on the design model: the applied bits and the tails solved at updates."""
    x, bits, tails = np.array(d.x0, dtype=float), [], {}
    w, v = d.w.reshape(model.N, -1), d.v.reshape(model.N, -1)
    ctrl.reset()
    for k in range(model.N):
        act = ctrl.step(k, x @ model.C.T + v[k] if ctrl.measures(k) else None)
        if act.tail is not None:
            tails[k] = np.asarray(act.tail.bits, dtype=np.int8)
        bits.append(act.bit)
        x = model.step(x, model.levels[act.bit]) + w[k] @ model.Bw.T
    return np.array(bits), tails


def test_a_lookup_table_may_update_at_its_measurement(tmp_path, capsys):
    """paper-smsu's own plan measures and updates at 16: a table for (16, 16) is built, and run
    with it updates at 16 with no online integer program."""
    table = str(tmp_path / "t.json")
    assert main(["lut", "--measure", "16", "--update", "16", "--out", table, "--samples", "200"]) == 0
    capsys.readouterr()
    assert main(["run", "--lut", str(tmp_path / "t.json"), "--rrd", str(tmp_path / "r.rrd"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["update_times"] == [16] and out["ip_solved"] == 0
    code = main(["lut", "--measure", "15", "--out", str(tmp_path / "u.json")])
    assert code == 2 and "paper-smsu's plan measures at [16]" in capsys.readouterr().err


@pytest.mark.slow
def test_energy_weight_trades_switches_for_error(leg):
    res = energy_tradeoff(leg, weights=(0.0, 1e8), measurements=range(3), samples=1000)
    plain, frugal = res["open_loop_energy"]
    assert frugal["open_loop_switches"] < plain["open_loop_switches"]
    assert frugal["mean_switches"] < plain["mean_switches"]
    assert frugal["mean_cost"] > 0.9 * plain["mean_cost"]
    rows = res["sensing_energy"]
    assert [r["measurements"] for r in rows] == [0, 1, 2]
    assert rows[1]["sensor_J"] == pytest.approx(5e-7) and rows[0]["mean_cost"] > rows[1]["mean_cost"]


def test_choose_nominal_lowers_the_expected_closed_loop_cost(leg_high):
    """Single update at 23: E cost = J + E residual, and the chosen sequence lowers the residual."""
    c = choose_nominal_sequence(leg_high, (17, 23), 23, samples=20000, seed=0, grid=11)
    assert c["criterion"] < 0.6 * c["criterion_default"]
    draws = draw_noise(leg_high, np.random.default_rng(4242), 4000)  # fresh draws
    new = closed_loop(leg_high, c["bits"], (17, 23), (23,), draws)
    old = closed_loop(leg_high, c["default_bits"], (17, 23), (23,), draws)
    se = new.cost.std(ddof=1) / np.sqrt(4000)
    assert new.cost.mean() < old.cost.mean() - 5 * se
    J = reduced_objective(leg_high, (17, 23))
    assert abs(new.cost.mean() - (J + new.tail_residual[23].mean())) < 3.5 * se
    assert open_loop_from_bits(leg_high, c["bits"]).nominal_cost < 50
    assert c["reduced_cost"] == pytest.approx(1404.2, abs=0.1)  # (17, 23) at Q = 50 (paper 1400)
    assert abs(new.cost.mean() - c["expected_cost"]) < 3.5 * se  # the identity, on fresh closed-loop draws


@pytest.mark.slow
def test_reproduce_small(tmp_path, capsys):
    code = main(
        [
            "reproduce",
            "--out",
            str(tmp_path / "rep"),
            "--samples",
            "60",
            "--grid-samples",
            "60",
            "--check-samples",
            "500",
            "--fresh-samples",
            "100",
            "--plant",
            "discrete",
            "--quiet",
            "--json",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    table = json.loads((tmp_path / "rep" / "table1.json").read_text())
    assert list(table) == ["open-loop", "SMSU", "TMSU", "TMSU-high", "TMTU-high"]
    for row in table.values():
        assert set(row) >= {
            "reduced",
            "monte_carlo",
            "stderr",
            "ip_bruteforce",
            "ip_reduced",
            "times_measure",
            "times_update",
        }
    assert table["SMSU"]["reduced"] == pytest.approx(405.4, rel=0.01)
    assert table["TMSU-high"]["times_measure"] == [17, 23]
    for row in ("SMSU", "TMSU", "TMSU-high", "TMTU-high"):
        best = table[row]["bruteforce_best"]
        assert best["samples"] == 500 and best["grid_samples"] == 60 and best["stderr"] > 0
        # the row's own point is among those re-run, so the best on fresh draws is at least as good
        assert best["difference_to_reference"] <= 0
    assert table["TMSU"]["paired_difference"]["minus"] == "SMSU"
    assert table["TMTU-high"]["ip_reduced"] == 9001  # 1000 + 6 x 1000 (Case 2's tries) + 2000 + 1
    beyond = json.loads((tmp_path / "rep" / "beyond.json").read_text())
    assert [r["case"] for r in beyond][:2] == ["TMSU-high", "TMTU-high"]
    for r in beyond:
        assert len(r["nominal_bits"]) == 25 and set(r["nominal_bits"]) <= {"0", "1"} and r["samples"] == 100
        assert r["nominal_bits"] in (tmp_path / "rep" / "report.md").read_text()
    import matplotlib.image

    for n in range(3, 12):
        img = matplotlib.image.imread(tmp_path / "rep" / f"fig{n}.png")
        assert img.shape[0] > 300 and img[..., :3].std() > 0.05, n  # a drawing, not a blank page
    text = (tmp_path / "rep" / "report.md").read_text()
    assert all(f"](fig{n}.png)" in text for n in range(3, 12)) and "](pareto.png)" in text
    report = (tmp_path / "rep" / "report.md").read_text()
    assert "| SMSU | 406.0 | 405.4 |" in report and out["out"].endswith("report.md")
    assert "## Reading the paper's numbers" in report and "with the 0.1 rad the paper prints" in report
    from rerun.chunk import RrdReader

    from onoff_cosim.orchestrator.record.run import entity_row_counts

    rows = entity_row_counts(tmp_path / "rep" / "report.rrd")  # Table I and Figs. 3-8 as Rerun views
    assert "/table1" in rows and "/fig7/heat_map" in rows and "/fig8/heat_map" in rows
    assert rows["/fig5/reduced_objective_eq_14"] == 25  # the reduced objective at each measurement time
    table = [c for c in RrdReader(str(tmp_path / "rep" / "report.rrd")).stream() if c.entity_path == "/table1"]
    batch = table[0].to_record_batch()
    text = batch.column(next(n for n in batch.schema.names if n.endswith(":text"))).to_pylist()[0][0]
    assert "| SMSU | 406.0 | 405.4 |" in text


@pytest.mark.slow
def test_table_I_monte_carlo_on_the_fmu(tmp_path):
    """Table I's Monte Carlo column on the FMU plant with the paper's 1000 samples (3 standard errors)."""
    smsu = run_campaign(
        "paper-smsu", samples=1000, seed=0, out_dir=tmp_path / "smsu", workers=2, progress=False
    ).summary()
    tmsu = run_campaign(
        "paper-tmsu", samples=1000, seed=0, out_dir=tmp_path / "tmsu", workers=2, progress=False
    ).summary()
    assert abs(smsu["mean_cost"] - 404.1) < 3 * smsu["stderr"]
    assert abs(smsu["open_loop_mean_cost"] - 697.9) < 3 * smsu["open_loop_stderr"]
    assert abs(tmsu["mean_cost"] - 350.3) < 3 * tmsu["stderr"]
    assert smsu["ip_solved"] == 1000


@pytest.mark.slow
def test_closed_loop_schedule_beats_the_papers_high_disturbance_results(leg_high):
    """Times scored by J + expected residual: the prediction holds on fresh draws and beats Table I's 1565.5."""
    s = closed_loop_schedule(leg_high, 2, seed=0, nominal_samples=20000)
    assert s.Tu == s.times[-1] and s.times[-1] <= 22  # leaves inputs to act, unlike (17, 23)
    assert s.reduced_cost > 1279.5 and s.residual > 0  # no pair beats the reduced floor 1280.0 at (18, 24)
    draws = draw_noise(leg_high, np.random.default_rng(9090), 8000)
    res = closed_loop(leg_high, s.bits, s.times, (s.Tu,), draws)
    se = res.cost.std(ddof=1) / np.sqrt(8000)
    assert abs(res.cost.mean() - s.expected_cost) < 3.5 * se
    assert res.cost.mean() + 3 * se < 1565.5 < 1802.3


# -- campaign identity, damaged files, one writer (issue 10) ---------------------------------------


def _smsu_copy(tmp_path, Q: float = 10.0):
    path = tmp_path / "scenario.toml"
    path.write_text(f'[scenario]\nextends = "paper-smsu"\n[noise]\nQ = {Q}\n')
    return str(path)


def test_resume_refuses_an_edited_scenario_and_names_the_change(tmp_path):
    scenario, out = _smsu_copy(tmp_path), tmp_path / "mc"
    run_campaign(scenario, samples=60, seed=1, plant="discrete", out_dir=out, progress=False)
    (out / "samples.parquet").unlink()
    _smsu_copy(tmp_path, Q=40.0)  # the file is edited between the kill and the resume
    with pytest.raises(UserError, match=r"scenario \[noise\] Q: 10\.0 saved, 40\.0 now"):
        run_campaign(scenario, samples=60, seed=1, plant="discrete", out_dir=out, progress=False, resume=True)


def test_missing_or_damaged_campaign_json_is_refused_with_a_way_out(tmp_path):
    out = tmp_path / "mc"
    run_campaign("paper-smsu", samples=60, seed=1, plant="discrete", out_dir=out, progress=False)
    (out / "campaign.json").write_text("{ not json")
    with pytest.raises(UserError, match=r"campaign.json is damaged .* remove .* to start over"):
        run_campaign("paper-smsu", samples=60, seed=1, plant="discrete", out_dir=out, progress=False, resume=True)
    (out / "campaign.json").unlink()
    with pytest.raises(UserError, match="holds result chunks but no campaign.json"):
        run_campaign("paper-tmsu", samples=60, seed=1, plant="discrete", out_dir=out, progress=False, resume=True)


def test_a_damaged_chunk_is_run_again_with_the_same_numbers(tmp_path, capsys):
    out = tmp_path / "mc"
    full = run_campaign("paper-smsu", samples=120, seed=4, plant="discrete", out_dir=out, progress=False)
    chunks = sorted((out / "chunks").glob("samples-*.npz"))
    chunks[1].write_bytes(chunks[1].read_bytes()[:100])  # truncated, as by a full disk
    again = run_campaign("paper-smsu", samples=120, seed=4, plant="discrete", out_dir=out, progress=False, resume=True)
    assert "is damaged" in capsys.readouterr().err
    _same(full, again)


def test_one_campaign_writes_a_folder_at_a_time(tmp_path):
    import fcntl
    import os

    out = tmp_path / "mc"
    out.mkdir()
    fd = os.open(out / ".lock", os.O_RDWR | os.O_CREAT)
    os.write(fd, b"4242")
    fcntl.flock(fd, fcntl.LOCK_EX)  # as another campaign holds it
    try:
        with pytest.raises(UserError, match=r"another campaign \(pid 4242\) is writing"):
            run_campaign("paper-smsu", samples=60, seed=1, plant="discrete", out_dir=out, progress=False)
    finally:
        os.close(fd)
    run_campaign("paper-smsu", samples=60, seed=1, plant="discrete", out_dir=out, progress=False)  # free again


@pytest.mark.slow  # the 10 s connect timeout of distributed
def test_an_unreachable_dask_scheduler_leaves_nothing_behind(tmp_path):
    pytest.importorskip("distributed")
    out = tmp_path / "mc"
    with pytest.raises(UserError, match="cannot reach the scheduler"):
        run_campaign("paper-smsu", samples=60, seed=1, out_dir=out, progress=False, dask_address="tcp://127.0.0.1:9")
    assert not out.exists()
    run_campaign("paper-smsu", samples=60, seed=1, plant="discrete", out_dir=out, progress=False)  # a plain rerun


def test_montecarlo_text_summary_of_one_sample(tmp_path, capsys):
    code = main(["montecarlo", "paper-smsu", "--samples", "1", "--plant", "discrete", "--out", str(tmp_path / "one")])
    out = capsys.readouterr().out
    assert code == 0 and "1 samples" in out and "+- n/a" in out  # one sample has no standard error


def _lut_file(tmp_path, capsys, scenario="paper-smsu"):
    path = tmp_path / f"{scenario}-lut.json"
    assert main(["lut", scenario, "--out", str(path), "--samples", "200", "--json"]) == 0
    capsys.readouterr()
    return path


def test_a_lookup_table_for_another_scenario_is_refused(tmp_path, capsys):
    other = tmp_path / "other.toml"
    other.write_text('[scenario]\nextends = "paper-smsu"\n[noise]\nQ = 50.0\n[sensing]\ntimes = [16]\n')
    lut = _lut_file(tmp_path, capsys, str(other))  # same steps, another disturbance: another optimum
    code = main(["run", "--lut", str(lut), "--rrd", str(tmp_path / "r.rrd")])
    err = capsys.readouterr().err
    assert code == 2 and "made for another scenario or plan than paper-smsu" in err


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["sequences"][0].__setitem__(0, 2), "sequences: entry 2 is not a whole number in 0..1"),
        (lambda d: d["sequences"][0].__setitem__(0, -1), "sequences: entry -1 is not a whole number in 0..1"),
        (lambda d: d["sequences"].__setitem__(0, d["sequences"][0][:3]), "sequences: must be a rectangular list"),
        (lambda d: d["index"].__setitem__(0, 99), "index: entry 99 is not a whole number"),
        (lambda d: d.__setitem__("breakpoints", d["breakpoints"][::-1]), "breakpoints: must be strictly increasing"),
        (lambda d: d.__setitem__("measure_step", 16.7), "measure_step: must be a whole number >= 0, got 16.7"),
        (lambda d: d.pop("fingerprint"), "missing fingerprint"),
        (lambda d: d.__setitem__("y_range", ["a", 1]), "y_range: must be a list of numbers"),
    ],
    ids=["bit-2", "bit-minus-1", "ragged", "index-99", "unsorted", "step-16.7", "no-fingerprint", "strings"],
)
def test_lookup_table_contents_are_checked_field_by_field(tmp_path, capsys, edit, message):
    from onoff_cosim.orchestrator.config.lutfile import table_digest

    path = _lut_file(tmp_path, capsys)
    data = json.loads(path.read_text())
    if len(data["breakpoints"]) < 2:
        pytest.skip("needs a table with at least two breakpoints")
    edit(data)
    data.pop("digest")
    data["digest"] = table_digest(data)  # a careful liar: the field checks, not the digest, refuse it
    path.write_text(json.dumps(data))
    code = main(["run", "--lut", str(path), "--rrd", str(tmp_path / "r.rrd")])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err, err


def test_campaign_recording(tmp_path, capsys):
    """montecarlo --rrd: every final state as a point (closed and open loop), the cost histograms,
    the running mean on the sample timeline, the first trajectories, the summary inside."""
    from rerun.chunk import RrdReader

    from onoff_cosim.orchestrator.record.run import entity_row_counts

    rrd = tmp_path / "camp.rrd"
    argv = ["montecarlo", "paper-smsu", "--samples", "60", "--plant", "discrete", "--out", str(tmp_path / "mc")]
    assert main(argv + ["--rrd", str(rrd), "--quiet", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["rrd"] == str(rrd)
    points = {}
    for chunk in RrdReader(str(rrd)).stream():
        if chunk.entity_path.startswith("/final_state/") and chunk.entity_path.endswith("_loop"):
            batch = chunk.to_record_batch()
            column = next(n for n in batch.schema.names if "positions" in n)
            points[chunk.entity_path] = len(batch.column(column)[0])
    assert points == {"/final_state/closed_loop": 60, "/final_state/open_loop": 60}
    # the histograms' x axis is in cost units: 40 bars at the bin centres, 0 to the 99th
    # percentile of all costs (issue 22: it was the bin numbers)
    bars = next(c for c in RrdReader(str(rrd)).stream() if c.entity_path == "/cost/histogram/closed_loop")
    centres = np.asarray(bars.to_record_batch().column("BarChart:abscissa").to_pylist()[0][0]["buffer"])
    import pyarrow.parquet as pq

    res = pq.read_table(tmp_path / "mc" / "samples.parquet")
    costs = np.concatenate([res.column(c).to_numpy() for c in ("cost", "open_loop_cost")])
    top = np.percentile(costs, 99)
    np.testing.assert_allclose(centres, (np.arange(40) + 0.5) * top / 40, rtol=1e-9)
    rows = entity_row_counts(rrd)
    assert rows["/cost/running_mean/closed_loop/mean"] == 60 and "/cost/histogram/open_loop" in rows
    assert "/summary" in rows and "/final_state/mean_cost_ellipse" in rows
    assert rows["/trajectories/theta/closed_loop/0"] == 25  # the discrete plant: one row per period
    assert sum(1 for k in rows if k.startswith("/trajectories/theta/closed_loop/")) == 50


@pytest.mark.slow  # five closed-loop plans (10 s)
def test_with_the_closed_loop_objective_a_measurement_more_never_costs_error(leg):
    """The energy study plans a = 0..4 for the closed-loop cost: the mean error does not rise
    with a (within 2 standard errors of the difference; common draws, 2000 samples), where
    the paper objective's fourth measurement made it worse (README, 329.0 -> 354.2)."""
    rows = energy_tradeoff(leg, weights=(0.0,), measurements=range(5), samples=2000)["sensing_energy"]
    assert [r["objective"] for r in rows] == ["closed-loop"] * 5
    for lo, hi in zip(rows, rows[1:], strict=False):
        assert hi["mean_cost"] <= lo["mean_cost"] + 2 * np.hypot(hi["stderr"], lo["stderr"]), (lo, hi)


def test_paired_check_resolves_what_separate_draws_cannot(leg):
    """Delaying SMSU's update from 16 to 17: the paired difference agrees with the difference of two
    independent 20,000-sample means, with a standard error at least five times smaller."""
    from onoff_cosim.orchestrator.campaign.studies import paired_check

    bits = open_loop_plan(leg).bits
    ref, late = ((16,), (16,)), ((16,), (17,))
    c = paired_check(leg, bits, [late, ref, late], ref, samples=20000, seed=(4, 1))
    assert c.points == (late, ref) and c.difference[1] == 0.0  # duplicates dropped, the reference kept once
    a = closed_loop(leg, bits, *late, draw_noise(leg, np.random.default_rng(101), 20000)).cost
    b = closed_loop(leg, bits, *ref, draw_noise(leg, np.random.default_rng(102), 20000)).cost
    se = np.hypot(a.std(ddof=1), b.std(ddof=1)) / np.sqrt(20000)
    assert abs(c.difference[0] - (a.mean() - b.mean())) < 3 * np.hypot(se, c.difference_stderr[0])
    assert c.difference_stderr[0] < se / 5
    assert c.difference[0] > 2 * c.difference_stderr[0]  # a delay costs, resolved (+1.5 % measured)
    assert not c.significant(0) and c.best == 1


def test_the_wall_time_of_a_resumed_campaign_is_the_total(tmp_path):
    """After --resume the wall time counted only the resumed part; now it adds what the
    interrupted run had spent when it saved its last chunk (wall.json), planning included."""
    out = tmp_path / "mc"
    first = run_campaign("paper-smsu", samples=130, seed=8, plant="discrete", out_dir=out, progress=False)
    assert json.loads((out / "wall.json").read_text())["wall_s"] == pytest.approx(first.wall_s)
    sorted((out / "chunks").glob("*.npz"))[-1].unlink()  # as if stopped before the last chunk
    (out / "samples.parquet").unlink()
    (out / "wall.json").write_text('{"wall_s": 100.0}')  # the interrupted run had spent 100 s
    again = run_campaign("paper-smsu", samples=130, seed=8, plant="discrete", out_dir=out, progress=False, resume=True)
    summary = again.summary()
    assert summary["wall_s"] == pytest.approx(100.0 + summary["wall_s_this_run"]) and summary["wall_s_this_run"] < 100
    assert json.loads((out / "summary.json").read_text())["wall_s"] == summary["wall_s"]


@pytest.mark.slow
def test_the_energy_study_plans_for_the_chosen_objective_and_counts_power(tmp_path, capsys):
    """The eq. (23) table planned with the paper objective whatever --objective said; the
    actuator energy was always 1/2 C V^2 a switch (576 nJ for a motor that spent 2.8 J)."""
    from onoff_cosim.orchestrator.config.scenario import load_scenario

    path = tmp_path / "motor.toml"
    path.write_text('[scenario]\nextends = "paper-smsu"\n[planning]\nactuation = "power"\nactuator_power = 2.0\n')
    argv = ["energy", str(path), "--weights", "0", "--max-measurements", "1", "--samples", "200", "--json"]
    assert main([*argv, "--objective", "closed-loop"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert [r["objective"] for r in res["open_loop_energy"]] == ["closed-loop"]
    assert res["actuation"] == "power" and res["actuator_unit_J"] == pytest.approx(2.0 * 1e-4, rel=1e-12)
    on_periods = int(open_loop_plan(load_scenario(path).model).bits.sum())  # weight 0: the plain open loop
    assert res["open_loop_energy"][0]["open_loop_actuator_J"] == pytest.approx(2e-4 * on_periods, rel=1e-12)
    assert main(["energy", str(path), "--weights", "0", "--max-measurements", "1", "--samples", "200"]) == 0
    text = capsys.readouterr().out
    assert "power while ON (200 uJ each)" in text and "times for the paper objective" in text


def test_a_runs_energy_is_recorded_in_its_own_unit(tmp_path, capsys):
    """A 2 W actuator ON for a few 100 us periods spends millijoules: the recording's energy
    series and panel are in uJ (2600 uJ; the leg's stay in nJ)."""
    from onoff_cosim.orchestrator.record.run import entity_row_counts

    path = tmp_path / "motor.toml"
    path.write_text('[scenario]\nextends = "paper-smsu"\n[planning]\nactuation = "power"\nactuator_power = 2.0\n')
    rrd = tmp_path / "m.rrd"
    assert main(["run", str(path), "--plant", "discrete", "--rrd", str(rrd), "--json"]) == 0
    import pyarrow.parquet as pq

    out = json.loads(capsys.readouterr().out)
    on = int(np.sum(pq.read_table(rrd.with_suffix(".parquet")).column("command").to_numpy()))
    rows = entity_row_counts(rrd)
    assert rows["/energy/actuator_uJ"] == rows["/energy/sensor_uJ"] == 25 and "/energy/actuator_nJ" not in rows
    assert out["energy"]["actuator_J"] == pytest.approx(2.0 * 1e-4 * on, rel=1e-12) and 1e-3 <= 2e-4 * on < 1


def test_a_second_energy_study_plans_nothing(monkeypatch, capsys):
    """energy's plans (one a weight, one a measurement count) go through the plan cache: run
    again, with the planner made to fail, it prints the same numbers; --replan plans again."""
    from onoff_cosim.orchestrator.config import plans

    argv = ["energy", "paper-smsu", "--weights", "0,1e7", "--max-measurements", "2", "--samples", "200", "--json"]
    assert main(argv) == 0
    first = json.loads(capsys.readouterr().out)

    def no_planning(*args, **kwargs):
        raise AssertionError("planned again")

    monkeypatch.setattr(plans, "plan", no_planning)
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out) == first
    with pytest.raises(AssertionError, match="planned again"):
        main([*argv, "--replan"])


def test_energy_takes_the_plan_file_for_the_scenarios_own_row(tmp_path, capsys):
    """energy --plan FILE: the energy-vs-error row of the scenario's own a (here 2) runs the
    file's plan (its times, said in the row), the other rows are planned; a plan for another
    objective or scenario is refused before any planning, exit 2."""
    scenario = tmp_path / "two.toml"
    scenario.write_text(
        '[scenario]\nextends = "paper-smsu"\n[sensing]\nmeasurements = 2\n[planning]\nobjective = "closed-loop"\n'
    )
    plan_file = tmp_path / "two.plan.json"
    assert main(["schedule", str(scenario), "--out", str(plan_file), "--json"]) == 0
    times = json.loads(capsys.readouterr().out)["measurements"]["times"]
    argv = ["energy", str(scenario), "--weights", "0", "--max-measurements", "2", "--samples", "200", "--json"]
    assert main([*argv, "--plan", str(plan_file)]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = {r["measurements"]: r for r in out["sensing_energy"]}
    assert rows[2]["plan_file"] and rows[2]["times_measure"] == times and not rows[1]["plan_file"]
    assert out["plan_file"] == {"path": str(plan_file), "measurements": 2}
    assert main([*argv, "--plan", str(plan_file), "--objective", "paper"]) == 2
    assert "planning.objective" in capsys.readouterr().err  # the scenario with --objective is another
    assert main(["energy", "paper-smsu", "--plan", str(plan_file)]) == 2
    assert "made for another scenario" in capsys.readouterr().err
    paper = tmp_path / "paper.toml"  # the paper objective's plan, for a study of closed-loop rows
    paper.write_text('[scenario]\nextends = "paper-smsu"\n[sensing]\nmeasurements = 2\n')
    assert main(["schedule", str(paper), "--out", str(tmp_path / "paper.plan.json")]) == 0
    capsys.readouterr()
    assert main(["energy", str(paper), "--plan", str(tmp_path / "paper.plan.json")]) == 2
    assert "pass --objective paper" in capsys.readouterr().err
