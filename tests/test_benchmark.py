"""The benchmark (issue 22): test sets, presets, the runner and its store, the reference, the
scores, the hard set and ``ctma benchmark`` / ``ctma hard-set``.

Expectations are computed here from the definitions: the sets' factors from the scenario
dicts' own numbers, a zero-residual reference from the noise-free truth, scores from small
tables with known answers.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pytest
from threadpoolctl import threadpool_limits

import constrained_tma as ctma
from constrained_tma.cli.main import main
from constrained_tma.metrics import polar_state
from constrained_tma.study import benchmark as bench
from constrained_tma.study.bench_summary import REACHED_RTOL, scored, summary
from constrained_tma.study.convergence import curves
from constrained_tma.study.hard_set import collect_hard
from constrained_tma.study.harness import sweep
from constrained_tma.study.presets import PRESETS, preset_options
from constrained_tma.study.testsets import TestSet, TestSetError, load_set, read_set, write_set
from constrained_tma.study.tma_set import SETTINGS


@pytest.fixture(scope="module")
def tma():
    return load_set("tma")


def _tiny(tma, count=4) -> TestSet:
    """A set "small": an unconstrained problem, a speed equality and two more, from the tma set."""
    picks = [p for p in tma.problems if p.mode == "unconstrained"][:1] + \
        [p for p in tma.problems if p.mode == "speed="][:1] + list(tma.problems[2:2 + count - 2])
    return dataclasses.replace(tma.subset(p.id for p in picks), name="small")


# -- test sets ------------------------------------------------------------------------------
def test_tma_set_spans_the_factors_the_issue_names(tma):
    assert len(tma.problems) >= 500
    tags = [t for p in tma.problems for t in p.tags]
    for motion in ("zero", "closing", "opening", "crossing"):
        assert tags.count(motion) >= 100
    for setting in SETTINGS:
        assert sum(p.mode == setting for p in tma.problems) >= 25
    ranges, off_axis, turns = [], [], 0
    for p in tma.problems:
        data = tma.scenarios[p.scenario]
        ranges.append(data["contact"]["range"])
        relative = (data["contact"]["bearing_deg"] - data["observer"]["heading_deg"]) % 360.0
        off_axis.append(min(relative % 180.0, 180.0 - relative % 180.0))
        turns += bool(data["observer"].get("legs"))
    assert 10.0 <= min(ranges) < 15.0 and 150.0 < max(ranges) <= 200.0
    assert 10.0 - 1e-9 <= min(off_axis) < 12.0 and max(off_axis) > 88.0
    assert turns >= 100
    levels = {tma.scenarios[p.scenario]["noise"]["delay_std_s"] for p in tma.problems}
    assert levels == {0.0, 1e-6, 1e-5, 5e-5}


def test_tma_set_is_the_same_on_every_build(tma):
    assert load_set("tma").digest == tma.digest


def test_a_problem_realizes_its_scenario_and_its_prior(tma):
    wrong = next(p for p in tma.problems if p.mode == "wrong speed=1.1")
    problem, truth = tma.realize(wrong)
    contact = tma.scenarios[wrong.scenario]["contact"]
    polar = polar_state(truth, problem)
    assert math.isclose(polar["range"], contact["range"], rel_tol=1e-12)
    assert math.isclose(polar["speed"], contact["speed"], rel_tol=1e-12)
    (bound,) = problem.constraints
    assert math.isclose(bound.lo, 1.1 * contact["speed"], rel_tol=1e-12) and bound.lo == bound.hi


def test_paper_set_is_the_coarse_grids_of_figures_4_to_8():
    paper = load_set("paper")
    # fig4 and fig5: 9 frequencies x 4 amplitudes, one mode; fig6 and fig7: 9 x 3 modes;
    # fig8: 9 frequencies x 5 runs x 3 modes (docs/paper.md's figure table, reproduce --quick).
    assert len(paper.problems) == 2 * 9 * 4 + 2 * 9 * 3 + 9 * 5 * 3
    assert {p.scenario for p in paper.problems} == {"fig4", "fig5", "fig6", "fig7", "fig8"}


def test_the_shipped_hard_set_loads_and_realizes(tma):
    hard = load_set("hard")
    assert hard.name == "hard" and len(hard.problems) >= 100
    ids = {p.id for p in hard.problems}
    assert ids <= {p.id for p in tma.problems} | {p.id for p in load_set("paper").problems}
    # a hard problem of the tma set is that problem, the same scenario and grid point
    spec = next(p for p in hard.problems if p.id.startswith("tma/"))
    mine, _ = hard.realize(spec)
    theirs, _ = tma.realize(next(p for p in tma.problems if p.id == spec.id))
    assert np.array_equal(mine.delays, theirs.delays)


def test_set_file_round_trip(tma, tmp_path):
    small = _tiny(tma)
    path = write_set(small, tmp_path / "small.json")
    again = load_set(str(path))
    assert again.digest == small.digest and [p.id for p in again.problems] == [p.id for p in small.problems]
    problem, _ = again.realize(again.problems[1])
    expected, _ = small.realize(small.problems[1])
    assert np.array_equal(problem.delays, expected.delays)


def _broken(tma, tmp_path, change) -> str:
    data = _tiny(tma).to_dict()
    change(data)
    path = tmp_path / "broken.json"
    path.write_text(json.dumps(data))
    with pytest.raises(TestSetError) as caught:
        read_set(path)
    return str(caught.value)


@pytest.mark.parametrize("change, words", [
    (lambda d: d["problems"][0].pop("mode"), ["'mode'", "non-empty string"]),
    (lambda d: d["problems"][1].update(frequency="one"), ["'frequency'", "finite number"]),
    (lambda d: d["problems"][1].update(run=-1), ["'run'", "integer >= 0"]),
    (lambda d: d["problems"][1].update(scenario="nowhere"), ["'nowhere'", "not a key"]),
    (lambda d: d["problems"][1].update(mode="fast"), ["mode 'fast'", "modes"]),
    (lambda d: d["problems"][1].update(colour="red"), ["unknown key 'colour'"]),
    (lambda d: d.update(problems=[]), ["no problems"]),
    (lambda d: d["problems"].append(dict(d["problems"][0])), ["more than once"]),
    (lambda d: d["scenarios"][d["problems"][0]["scenario"]]["sampling"].update(samples=2), ["samples = 2"]),
])
def test_a_malformed_set_file_names_file_problem_and_key(tma, tmp_path, change, words):
    message = _broken(tma, tmp_path, change)
    assert "broken.json" in message
    for word in words:
        assert word in message


# -- presets --------------------------------------------------------------------------------
@pytest.mark.parametrize("preset", list(PRESETS))
def test_every_preset_is_accepted_by_every_solver(tma, preset):
    problem, _ = tma.realize(_tiny(tma).problems[1])
    for solver, options in preset_options(preset, ctma.available_solvers()).items():
        impl = ctma.solvers.get_solver(solver)
        if solver != "scipy-lsq":
            impl.check(problem, {**impl.defaults, **options})


def test_a_variant_takes_its_familys_preset():
    for preset in PRESETS:
        paper = preset_options(preset, ["gauss-newton-paper"])["gauss-newton-paper"]
        assert paper == PRESETS[preset].get("gauss-newton", {})


def test_an_unknown_preset_is_refused():
    with pytest.raises(ValueError, match="unknown settings preset 'fast'"):
        preset_options("fast", ["gauss-newton"])


# -- the runner, the store, the reference ---------------------------------------------------
def test_runs_resume_and_leave_out_what_a_solver_cannot_take(tma, tmp_path, monkeypatch):
    small = _tiny(tma)
    out = tmp_path / "small.parquet"
    second, _ = small.realize(small.problems[1])

    def interrupted(*args, **kwargs):
        if np.array_equal(args[0].delays, second.delays):   # the second batch (one problem a batch here): Ctrl-C
            raise KeyboardInterrupt
        return ctma.solve(*args, **kwargs)

    monkeypatch.setattr(bench, "solve", interrupted)
    with pytest.raises(KeyboardInterrupt):
        bench.run_benchmark(small, ["gauss-newton", "scipy-lsq"], out=out)
    kept = bench.bench_frame(pd.concat([pd.read_parquet(p) for p in (tmp_path / "small.parquet.parts").glob("part-*")]))
    assert set(kept["problem"]) == {small.problems[0].id}       # the first batch was saved
    counted = []
    monkeypatch.setattr(bench, "solve", lambda *a, **k: counted.append(a[0]) or ctma.solve(*a, **k))
    table = bench.run_benchmark(small, ["gauss-newton", "scipy-lsq"], out=out)
    assert len(table) == 2 * len(small.problems)
    done, _ = small.realize(small.problems[0])
    assert counted and not any(np.array_equal(p.delays, done.delays) for p in counted)   # not solved again
    first = table[table["problem"] == small.problems[0].id].set_index("solver")
    assert first.loc["gauss-newton", "cost"] == kept.set_index("solver").loc["gauss-newton", "cost"]
    constrained = table[(table["mode"] != "unconstrained") & (table["solver"] == "scipy-lsq")]
    assert len(constrained) and not constrained["applicable"].any()
    assert (constrained["status"] == "NOT_APPLICABLE").all()
    counted.clear()
    again = bench.run_benchmark(small, ["gauss-newton", "scipy-lsq"], out=out)
    assert counted == [] and again["cost"].equals(table["cost"])


def test_starts_reach_every_task(tma):
    small = _tiny(tma, count=2)
    table = bench.run_benchmark(small, ["gauss-newton"], starts=3)
    assert (table["starts"] == 3).all() and (table["minima"] >= 1).all()
    problem, _ = small.realize(small.problems[1])
    best = ctma.solve(problem, "gauss-newton", starts=3)
    assert table.set_index("problem").loc[small.problems[1].id, "cost"] == best.cost


def test_the_reference_of_a_zero_residual_problem_is_the_truth(tma):
    data = json.loads(json.dumps(tma.scenarios[tma.problems[0].scenario]))
    data |= {"noise": {"delay_std_s": 0.0}, "perturbation": {"model": "none"}}
    data.pop("constraint", None)
    data["sweep"] |= {"amplitude": [0.0]}
    problem = tma.problems[0].__class__("exact", data["name"], "unconstrained", data["sweep"]["frequency"][0], 0.0,
                                        0.0, 0.0, 0, 0)
    exact = TestSet("exact", 1, "", {data["name"]: data}, (problem,), "exact")
    row = bench.reference(exact).iloc[0]
    _, truth = exact.realize(problem)
    p, _ = exact.realize(problem)
    # noise-free, unperturbed: the truth has zero residuals; the reference reaches it to round-off
    assert row["ref_cost"] <= 1e-12 * max(p.cost(p.x0), 1.0)
    assert np.allclose([row[f"ref_x_{s}"] for s in ("rx", "ry", "vx", "vy")], truth, rtol=1e-6, atol=1e-9)


def _table(rows) -> pd.DataFrame:
    base = {"set": "s", "preset": "default", "repeat": 0, "applicable": True, "iterations": 1, "wall_s": 1e-3,
            "cpu_s": 1e-3, "max_violation": 0.0, "kkt_stationarity": 0.0}
    return bench.bench_frame([{**base, **r} for r in rows])


def test_scores_against_the_reference():
    table = _table([
        {"problem": "a", "solver": "A", "success": True, "cost": 100.0},
        {"problem": "a", "solver": "B", "success": True, "cost": 100.0 * (1 + 2 * REACHED_RTOL)},
        {"problem": "b", "solver": "A", "success": False, "cost": 5.0},
        {"problem": "b", "solver": "B", "success": True, "cost": 9.0},     # below the reference's 10
        {"problem": "b", "solver": "C", "success": False, "applicable": False},
        # a success outside its bound by 1e-7 of the scale (within the front door's tolerance): cheaper, no better
        {"problem": "a", "solver": "D", "success": True, "cost": 90.0, "max_violation": 1e-7},
    ])
    reference = bench.reference_frame([{"set": "s", "problem": "a", "ref_cost": 100.0},
                                       {"set": "s", "problem": "b", "ref_cost": 10.0}])
    rows = scored(table, reference).set_index(["problem", "solver"])
    assert rows.loc[("a", "A"), "reached"] and not rows.loc[("a", "B"), "reached"]
    assert rows.loc[("a", "A"), "best_cost"] == 100.0 and not rows.loc[("a", "D"), "beat_reference"]
    assert rows.loc[("a", "B"), "worse_minimum"]
    assert rows.loc[("b", "B"), "beat_reference"] and rows.loc[("b", "B"), "reached"]
    assert rows.loc[("b", "B"), "best_cost"] == 9.0 and not rows.loc[("b", "A"), "reached"]
    scores = summary(rows.reset_index()).set_index("solver")
    assert scores.loc["A", "success"] == 0.5 and scores.loc["A", "reached"] == 0.5
    assert scores.loc["B", "worse_minimum"] == 0.5 and scores.loc["B", "beat_reference"] == 1
    assert scores.loc["C", "problems"] == 0
    # shifted geometric mean of 1 ms with a 10 ms shift: exp(mean(log(11))) - 10
    assert math.isclose(scores.loc["A", "sgm_cpu_ms"], 1.0, rel_tol=1e-12)


# -- convergence curves ---------------------------------------------------------------------
def test_curves_end_at_the_result_and_their_times_grow(tma):
    small = _tiny(tma)
    frame = curves(small, ["gauss-newton", "scipy-slsqp"], count=2)
    for (problem_id, solver), block in frame.groupby(["problem", "solver"]):
        spec = next(p for p in small.problems if p.id == problem_id)
        problem, _ = small.realize(spec)
        with threadpool_limits(1):      # as every executor runs its tasks (constrained_tma.study.executors)
            result = ctma.solve(problem, solver)
        assert block["iteration"].tolist() == list(range(len(block)))
        assert np.all(np.diff(block["time"].to_numpy()) >= 0.0)
        assert block["cost"].iloc[-1] == pytest.approx(result.cost, rel=1e-12)


# -- the hard set ---------------------------------------------------------------------------
def test_hard_problems_are_collected_from_a_benchmark_and_from_a_sweep(tma, tmp_path):
    small = _tiny(tma)
    path = write_set(small, tmp_path / "small.json")
    small = load_set(str(path))
    out = tmp_path / "small.parquet"
    bench.reference(small, out=tmp_path / "reference_small.parquet")
    table = bench.run_benchmark(small, ["gauss-newton"], overrides={"gauss-newton": {"max_iterations": 1}}, out=out)
    failed = set(table.loc[~table["success"], "problem"])
    assert failed
    hard = collect_hard([out])
    assert {p.id for p in hard.problems} >= failed
    sweep_out = tmp_path / "fig6.parquet"
    scenario = ctma.load_scenario("fig6")
    data = scenario.to_dict()
    data["sweep"]["frequency"] = [0.5, 2.0]
    sweep(ctma.Scenario.from_dict(data), ["gauss-newton"], out=sweep_out,
          options={"gauss-newton": {"max_iterations": 1}})
    from_sweep = collect_hard([sweep_out])
    assert len(from_sweep.problems) == 2 * 3       # every task failed at one iteration
    problem, _ = from_sweep.realize(from_sweep.problems[0])
    assert problem.samples == scenario.sampling["samples"]


# -- the command line -----------------------------------------------------------------------
def _cli(capsys, *argv):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("argv, words", [
    (["--set", "nowhere"], ["unknown test set 'nowhere'"]),
    (["--settings", "fast"], ["unknown settings preset 'fast'"]),
    (["--option", "colour=1"], ["--option colour"]),
])
def test_benchmark_bad_input_is_one_line_and_exit_2(capsys, tmp_path, argv, words):
    code, _, err = _cli(capsys, "benchmark", *argv, "--out", tmp_path / "b", "--quiet")
    assert code == 2 and len(err.strip().splitlines()) == 1
    for word in words:
        assert word in err


def test_benchmark_refuses_an_empty_or_malformed_set_file(capsys, tmp_path):
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"name": "e", "version": 1, "scenarios": {}, "problems": []}))
    code, _, err = _cli(capsys, "benchmark", "--set", empty, "--out", tmp_path / "b", "--quiet")
    assert code == 2 and "no problems" in err and "empty.json" in err
    garbage = tmp_path / "garbage.json"
    garbage.write_text("{not json")
    code, _, err = _cli(capsys, "benchmark", "--set", garbage, "--out", tmp_path / "b", "--quiet")
    assert code == 2 and "garbage.json" in err and len(err.strip().splitlines()) == 1


def test_benchmark_writes_tables_report_and_figures(capsys, tma, tmp_path):
    path = write_set(_tiny(tma), tmp_path / "small.json")
    out = tmp_path / "b"
    argv = ["benchmark", "--set", path, "--solver", "gauss-newton,scipy-lsq", "--curves", "2", "--workers", "1",
            "--out", out, "--quiet"]
    code, stdout, _ = _cli(capsys, *argv)
    assert code == 0 and "gauss-newton" in stdout
    report = (out / "benchmark.md").read_text()
    assert "## Set `small`" in report and "reached ref" in report
    for stem in ("performance_profile_CPU_time", "performance_profile_iterations", "data_profile_CPU_time",
                 "convergence"):
        assert (out / f"{stem}_small_default.png").is_file()
    code, _, _ = _cli(capsys, *argv)      # from the tables: nothing solved again
    assert code == 0
    starved = tmp_path / "starved"       # one iteration: every gauss-newton solve fails, every problem is hard
    code, _, _ = _cli(capsys, *argv[:-3], "--out", starved, "--quiet", "--option", "max_iterations=1", "--curves", "0")
    assert code == 0
    code, stdout, _ = _cli(capsys, "hard-set", starved / "small.parquet", "--out", tmp_path / "hard.json")
    assert code == 0 and len(load_set(str(tmp_path / "hard.json")).problems) == len(_tiny(tma).problems)
