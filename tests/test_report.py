"""report.md: the numbers in its tables, parsed back, equal those recomputed here from the rows."""

from __future__ import annotations

import math
import os
import re
import statistics
import sys

import numpy as np
import pandas as pd
import pytest

import constrained_tma as ctma
from constrained_tma.report import markdown, report
from constrained_tma.study import comparison
from test_theory import hand_bound_stds

SOLVERS = ("alpha", "beta")
MODES = ("unconstrained", "equality")
FREQUENCIES = (0.5, 2.0)
RUNS = 3
PARAMS = {"range": "L", "bearing": "deg", "speed": "L/s", "course": "deg"}
# The tables print 4 significant digits: a printed value is within 5e-4 relative of the truth.
PRINT_RTOL = 6e-4


def synthetic_table() -> pd.DataFrame:
    """Sweep rows with known numbers: beta sits 1e-3 above alpha's cost on some tasks (a local
    minimum), one failed row has the lowest cost of its task (it must not set the minimum)."""
    rng = np.random.default_rng(7)
    rows = []
    for f in FREQUENCIES:
        for run in range(RUNS):
            for mode in MODES:
                best = float(rng.uniform(1.0, 5.0))
                for solver in SOLVERS:
                    excess = 1e-3 if (solver == "beta" and run == 1) else float(rng.uniform(0.0, 1e-9))
                    row = dict(scenario="fig6", solver=solver, mode=mode, frequency=f, amplitude=1e-3, run=run,
                               seed=0, success=True, status="SUCCESS", message="Converged.",
                               iterations=int(rng.integers(3, 40)), evaluations=int(rng.integers(4, 80)),
                               solve_time=float(rng.uniform(1e-4, 5e-2)), cost=best * (1.0 + excess),
                               max_violation=0.0 if mode == "unconstrained" else float(rng.uniform(0, 1e-9)),
                               mirror=bool(rng.uniform() < 0.3))
                    row |= {f"err_{p}": float(rng.normal(scale=s)) for p, s in
                            zip(PARAMS, (5.0, 0.01, 0.02, 60.0))}
                    rows.append(row)
    table = pd.DataFrame(rows)
    lowest = (table["solver"] == "beta") & (table["mode"] == "equality") & (table["frequency"] == 2.0) \
        & (table["run"] == 0)
    table.loc[lowest, ["success", "status", "cost"]] = [False, "MAX_ITERATIONS", 1e-3]
    broken = (table["solver"] == "alpha") & (table["mode"] == "unconstrained") & (table["frequency"] == 0.5) \
        & (table["run"] == 2)
    table.loc[broken, ["success", "status", "cost", "err_range"]] = [False, "NUMERICAL_ERROR", np.nan, np.nan]
    return table


def row_cells(line: str) -> list[str]:
    """The cells of a markdown table row, padding stripped (split on the unescaped ``|``; an
    escaped ``\\|`` stays in its cell as written)."""
    return [cell.strip() for cell in re.split(r"(?<!\\)\|", line.strip())[1:-1]]


def parse_tables(markdown: str) -> list[list[dict[str, str]]]:
    """Every markdown table in ``markdown`` as a list of {header: cell} rows."""
    tables, block = [], []
    for line in [*markdown.splitlines(), ""]:
        if line.startswith("|"):
            block.append(row_cells(line))
        elif block:
            header, _, *body = block
            tables.append([dict(zip(header, cells)) for cells in body])
            block = []
    return tables


def section(markdown: str, scenario: str) -> str:
    start = markdown.index(f"## Scenario `{scenario}`")
    end = markdown.find("\n## ", start + 1)
    return markdown[start:] if end < 0 else markdown[start:end]


def table_with(tables, column):
    (found,) = [t for t in tables if t and column in t[0]]
    return {(row["solver"], row["mode"]): row for row in found}


def expected_numbers(table: pd.DataFrame) -> dict:
    """Recomputed with plain Python over the row records."""
    records = table.to_dict("records")
    best = {}
    for r in records:
        if r["success"]:
            task = (r["mode"], r["frequency"], r["amplitude"], r["run"])
            best[task] = min(best.get(task, math.inf), r["cost"])
    out = {}
    for solver in SOLVERS:
        for mode in MODES:
            mine = [r for r in records if r["solver"] == solver and r["mode"] == mode]
            ok = [r for r in mine if r["success"]]
            times = [1e3 * r["solve_time"] for r in ok]
            gaps = [(r["cost"] - best[(r["mode"], r["frequency"], r["amplitude"], r["run"])])
                    / max(best[(r["mode"], r["frequency"], r["amplitude"], r["run"])], 1e-12) for r in ok]
            out[(solver, mode)] = {
                "tasks": len(mine), "succeeded": len(ok), "success (%)": 100.0 * len(ok) / len(mine),
                "median time (ms)": statistics.median(times),
                "SGM time (ms, shift 10)": math.exp(sum(math.log(t + 10.0) for t in times) / len(times)) - 10.0,
                "median iterations": statistics.median(r["iterations"] for r in ok),
                "median evaluations": statistics.median(r["evaluations"] for r in ok),
                "max violation (scaled)": max(r["max_violation"] for r in ok),
                **{f"RMS {p} ({u})": math.sqrt(sum(r[f"err_{p}"] ** 2 for r in ok) / len(ok))
                   for p, u in PARAMS.items()},
                "max cost gap": max(gaps), "gaps > 1e-05": sum(g > 1e-5 for g in gaps),
                "mirrors": sum(r["mirror"] for r in ok),
            }
    return out


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("report")
    figs = out_dir / "figs"
    figs.mkdir()
    inside = [figs / "fig6a_alpha.png", figs / "fig6b_beta.svg"]
    outside = tmp_path_factory.mktemp("elsewhere") / "fig4.pdf"
    for path in (*inside, outside):
        path.write_bytes(b"not really an image")
    table = synthetic_table()
    path = report.write_report({"fig6": table}, out_dir, [*inside, outside])
    return path, table, inside, outside


def test_report_numbers_match_recomputed(written):
    path, table, _, _ = written
    assert path.name == "report.md"
    tables = parse_tables(section(path.read_text(), "fig6"))
    printed = {**{k: dict(v) for k, v in table_with(tables, "success (%)").items()}}
    for key, row in table_with(tables, "RMS range (L)").items():
        printed[key].update(row)
    expected = expected_numbers(table)
    assert set(printed) == set(expected)
    for key, numbers in expected.items():
        for column, value in numbers.items():
            assert float(printed[key][column]) == pytest.approx(value, rel=PRINT_RTOL, abs=1e-300), (key, column)


def test_cost_gap_flags_the_local_minimum_and_ignores_failures(written):
    path, table, _, _ = written
    accuracy = table_with(parse_tables(section(path.read_text(), "fig6")), "max cost gap")
    # beta is 1e-3 above alpha on every run-1 task; the failed beta row with cost 1e-3 sets no minimum,
    # else alpha's gap on that task would be ~1e3.
    assert float(accuracy[("beta", "unconstrained")]["max cost gap"]) == pytest.approx(1e-3, rel=1e-2)
    assert accuracy[("beta", "equality")]["gaps > 1e-05"] == str(len(FREQUENCIES))
    assert float(accuracy[("alpha", "equality")]["max cost gap"]) < 1e-6


def test_failures_are_counted_by_status(written):
    path, _, _, _ = written
    text = section(path.read_text(), "fig6")
    assert "failed rows: 2 of 24" in text
    failures = table_with(parse_tables(text), "status")
    assert {k: (v["status"], v["rows"]) for k, v in failures.items()} == {
        ("beta", "equality"): ("MAX_ITERATIONS", "1"), ("alpha", "unconstrained"): ("NUMERICAL_ERROR", "1")}


def test_environment_header(written):
    path, _, _, _ = written
    env = {row["item"]: row["value"] for row in parse_tables(path.read_text())[0]}
    assert env["numpy"] == np.__version__ and env["pandas"] == pd.__version__
    assert env["cores"] == str(os.cpu_count())
    assert env["Python"] == sys.version.split()[0]
    assert env["CPU"] and env["date (UTC)"][:2] == "20"
    for name in ("scipy", "casadi", "qpsolvers", "clarabel", "cvxpy", "matplotlib"):
        assert name in env
    text = path.read_text()
    assert "shift s = 10 ms" in text and "times in ms" in text


def test_figure_links_are_relative_and_resolve(written):
    path, _, inside, outside = written
    text = path.read_text()
    assert "figs/fig6a_alpha.png" in section(text, "fig6") and "figs/fig6b_beta.svg" in section(text, "fig6")
    other = text[text.index("## Other figures"):]
    (link,) = [line.split("](")[1].rstrip(")") for line in other.splitlines() if "fig4" in line]
    assert not os.path.isabs(link)
    assert (path.parent / link).resolve() == outside.resolve()


def test_figure_paths_given_late_give_the_same_report(written, tmp_path):
    """``ctma reproduce`` hands the report a callable that waits for the figures: it is called
    once, after everything else, and the report is the one the list of paths gives."""
    path, table, inside, outside = written
    calls = []

    def late():
        calls.append(1)
        return [*inside, outside]

    before = path.read_text()
    again = report.write_report({"fig6": table}, path.parent, late)

    def undated(text):
        return [line for line in text.splitlines() if not line.startswith("| date (UTC)")]

    assert calls == [1]
    assert undated(again.read_text()) == undated(before)


def test_modes_table_describes_whatever_constraints_a_mode_has(tmp_path):
    texts = {"unconstrained": "", "equality": "speed = 0.01 L/s",
             "mix": "speed in [0, 0.02] L/s; course in [350, 20] deg; range_at(6) >= 40 L; known side: offset_at(0) >= 0 L"}
    base = synthetic_table()
    rows = [base.assign(mode=mode, constraints=text) for mode, text in texts.items()]
    table = pd.concat(rows, ignore_index=True)
    figure = tmp_path / "ratio_fig6_mix_alpha.png"
    figure.write_bytes(b"not really an image")
    text = section(report.write_report({"fig6": table}, tmp_path, [figure]).read_text(), "fig6")
    (modes,) = [t for t in parse_tables(text) if t and list(t[0]) == ["mode", "constraints"]]
    assert {row["mode"]: row["constraints"] for row in modes} == {**texts, "unconstrained": "none"}
    assert "ratio_fig6_mix_alpha" in text      # the generic ratio figure is linked in its scenario's section
    summary = report.summarize(table)
    assert dict(zip(summary["mode"], summary["constraints"])) == {**texts, "unconstrained": "none"}
    # A hand-made table without the column says so rather than guessing (read_table fills an old one).
    assert set(report.modes_table(base)["constraints"]) == {"n/a"}


def test_shifted_geometric_mean_closed_form():
    # exp(mean(ln(t + 10))) - 10 for t = 0, 30: sqrt(10 * 40) - 10 = 10
    assert comparison.shifted_geometric_mean([0.0, 30.0], 10.0) == pytest.approx(10.0)
    assert math.isnan(comparison.shifted_geometric_mean([], 10.0))


def test_cost_gaps_are_nan_for_failed_rows():
    table = synthetic_table()
    gaps = comparison.cost_gaps(table)
    assert gaps[~table["success"]].isna().all() and (gaps[table["success"]] >= 0).all()


def test_markdown_table_cells():
    frame = pd.DataFrame({"name": ["a|b", "c"], "value": [1.234567, np.nan], "count": [3, 4]})
    header, align, *rows = [row_cells(line) for line in markdown.markdown_table(frame).splitlines()]
    assert header == ["name", "value", "count"]
    assert all(re.fullmatch(r":?-+:?", a) for a in align)
    assert [a[0] + a[-1] for a in align] == [":-", "-:", "-:"]    # text left-aligned, numbers right
    assert rows == [["a\\|b", "1.235", "3"], ["c", "n/a", "4"]]


# -- efficiency against the Cramer-Rao bound ------------------------------------------------
LEVELS = (1e-6, 5e-5)
CRLB_MODES = ("unconstrained", "equality", "inequality")


def straight_array_table() -> pd.DataFrame:
    """Rows of the built-in crlb scenario with known errors: per level, errors of about the bound's
    size; run 3 of every mode failed, run 2 of the unconstrained mode a mirror solution."""
    rng = np.random.default_rng(3)
    rows = []
    for level in LEVELS:
        for mode in CRLB_MODES:
            for run in range(5):
                row = dict(scenario="crlb", solver="alpha", mode=mode, frequency=1.0, amplitude=0.0, delay_std_s=level,
                           run=run, seed=0, success=run != 3, status="SUCCESS" if run != 3 else "MAX_ITERATIONS",
                           message="", iterations=5, evaluations=6, solve_time=1e-3, cost=1.0, max_violation=0.0,
                           mirror=run == 2 and mode == "unconstrained")
                scale = {"range": 1e4, "bearing": 50.0, "speed": 0.2, "course": 1.8e5}
                row |= {f"err_{p}": float(rng.normal()) * scale[p] * level for p in PARAMS}
                if mode == "equality":
                    row["err_speed"] = 0.0
                rows.append(row)
    return pd.DataFrame(rows)


def efficiency_section(path) -> list[dict[str, str]]:
    text = section(path.read_text(), "crlb")
    text = text[text.index("### Efficiency against the Cramér-Rao bound"):]
    return parse_tables(text)


@pytest.mark.parametrize("given", [True, False], ids=["scenario given", "built-in by name"])
def test_efficiency_table_matches_recomputed(tmp_path, given):
    table = straight_array_table()
    crlb = ctma.load_scenario("crlb")
    path = report.write_report({"crlb": table}, tmp_path, scenarios={"crlb": crlb} if given else None)
    efficiency, bounds = efficiency_section(path)
    case = crlb.realize()
    truth = np.array(case.truth)
    records = table.to_dict("records")
    assert {(r["mode"], float(r["delay std (s)"])) for r in efficiency} == {(m, l) for m in CRLB_MODES for l in LEVELS}
    for printed in efficiency:
        mode, level = printed["mode"], float(printed["delay std (s)"])
        mine = [r for r in records if r["mode"] == mode and r["delay_std_s"] == level and r["success"]]
        kept = [r for r in mine if not r["mirror"]]
        assert printed["solver"] == "alpha"
        assert printed["runs"] == str(len(kept)) and printed["mirrors left out"] == str(len(mine) - len(kept))
        assert printed["bound"] == ("speed-fixed" if mode == "equality" else "unconstrained")
        stds = hand_bound_stds(case.problem, truth, level, speed_fixed=mode == "equality")
        for p in PARAMS:
            if mode == "equality" and p == "speed":
                assert printed[p] == "-"
                continue
            rmse = math.sqrt(sum(r[f"err_{p}"] ** 2 for r in kept) / len(kept))
            assert float(printed[p]) == pytest.approx(rmse / stds[p], rel=PRINT_RTOL), (mode, level, p)
    for printed in bounds:
        stds = hand_bound_stds(case.problem, truth, float(printed["delay std (s)"]),
                               speed_fixed=printed["bound"] == "speed-fixed")
        for p, unit in PARAMS.items():
            assert float(printed[f"{p} ({unit})"]) == pytest.approx(stds[p], rel=PRINT_RTOL, abs=1e-300)


def test_no_efficiency_section_with_mismodelling(written):
    path, _, _, _ = written
    assert "Efficiency against" not in path.read_text()  # fig6: distortion, no bound applies


# -- cost gaps per task: every sweep axis ---------------------------------------------------
def test_cost_gaps_of_one_solver_over_two_noise_levels_are_zero():
    data = ctma.load_scenario("fig6").to_dict()
    data["sampling"]["samples"] = 30
    data["constraint"] = []
    data["sweep"].update(frequency=[0.5, 2.0], amplitude=[1e-3], runs=2, delay_std_s=[1e-5, 5e-5])
    from constrained_tma.study import harness

    table = harness.sweep(ctma.Scenario.from_dict(data), ["gauss-newton"])
    assert set(table["delay_std_s"]) == {1e-5, 5e-5} and table["success"].all()
    # The costs of the two levels differ (each level's residuals are in its own noise's units), so a
    # grouping without the noise axis would see "local minima" in a sweep of one solver.
    keys = ["frequency", "amplitude", "run"]
    across = (table["cost"] - table.groupby(keys)["cost"].transform("min")) / table["cost"]
    assert (across > comparison.COST_GAP_TOL).sum() == len(table) // 2
    summary = report.summarize(table)
    assert summary["gaps > 1e-05"].tolist() == [0] and summary["max cost gap"].tolist() == [0.0]
    assert (comparison.cost_gaps(table) == 0.0).all()


# -- the claims table and the Monte Carlo intervals -------------------------------------------
def claim_tables(solvers=("gauss-newton",)):
    from test_claims import both, bump, monte_carlo_table, speed_table

    tables = {"fig4": speed_table("fig4", {1e-3: bump, -1e-3: bump}), "fig5": speed_table("fig5", {5e-3: bump}),
              **both({"equality": lambda f: {"speed": 0.0, "range": 0.5}, "inequality": lambda f: {}}),
              "fig8": monte_carlo_table(lambda f: 0.7 * bump(f))}
    solved = dict(status="SUCCESS", message="", iterations=5, evaluations=6, solve_time=1e-3, cost=1.0,
                  max_violation=0.0, mirror=False, seed=0)
    return {name: pd.concat([t.assign(solver=s, **solved) for s in solvers], ignore_index=True)
            for name, t in tables.items()}


def claims_part(text: str) -> str:
    start = text.index("## Paper claims")
    return text[start:text.index("\n## ", start + 1)]


def test_report_shows_the_claims_table_with_the_verdicts_of_the_rules(tmp_path):
    from constrained_tma.claims import base as claims_base, evaluate as claims

    tables = claim_tables()
    text = report.write_report(tables, tmp_path).read_text()
    part = claims_part(text)
    assert text.index("## Paper claims") < text.index("## Scenario `fig4`")
    (shown,) = parse_tables(part)
    assert list(shown[0]) == ["#", "claim", "paper", "measured", "verdict"]   # the one table of the section
    expected = claims.evaluate(tables, "gauss-newton")
    assert [r["#"] for r in shown] == [c.number for c in expected]
    assert {r["#"]: r["verdict"] for r in shown} == {c.number: c.verdict for c in expected}
    assert all(r["verdict"] in claims_base.VERDICTS for r in shown)
    verdicts = {r["#"]: r["verdict"] for r in shown}
    assert verdicts["1"] == verdicts["2"] == "reproduced"       # 78.74 L; bump peaks at 3 S_true, f_n = 1
    assert verdicts["5"] == "not evaluated"                     # fig5 holds no -theta0
    assert "Verdicts by solver" not in part


def test_report_lists_the_verdicts_of_every_solver(tmp_path):
    tables = claim_tables(("gauss-newton", "sqp-box"))
    part = claims_part(report.write_report(tables, tmp_path).read_text())
    main, by_solver = parse_tables(part)
    assert list(by_solver[0]) == ["#", "gauss-newton", "sqp-box"]
    assert [r["gauss-newton"] for r in by_solver] == [r["verdict"] for r in main]
    assert [r["sqp-box"] for r in by_solver] == [r["verdict"] for r in main]  # the same rows


def test_report_shows_monte_carlo_intervals_with_runs(tmp_path):
    from test_claims import RUNS

    tables = claim_tables()
    full = report.write_report(tables, tmp_path).read_text()
    text = section(full, "fig8")
    assert "### Monte Carlo uncertainty (95% CI, percentile bootstrap)" in text
    assert "Monte Carlo uncertainty" not in section(full, "fig4")     # one run per grid point
    (intervals,) = [t for t in parse_tables(text) if t and "9a 95% CI" in t[0]]
    fig8 = tables["fig8"]
    assert len(intervals) == 3 * fig8["frequency"].nunique()
    for printed in intervals:
        assert printed["runs"] == str(RUNS)
        if printed["mode"] == "unconstrained":
            assert printed["pairs"] == printed["9a 95% CI"] == "-"
            rows = fig8[(fig8["mode"] == "unconstrained") & np.isclose(fig8["frequency"], float(printed["f_n"]),
                                                                       rtol=1e-3)]
            rel = (rows["est_speed"] / rows["true_speed"] - 1.0).to_numpy()
            assert float(printed["mean speed error / S_true (8)"]) == pytest.approx(rel.mean(), rel=PRINT_RTOL,
                                                                                    abs=1e-6)
            low, high = (float(v) for v in printed["8 95% CI"].strip("[]").split(", "))
            half = 1.96 * rel.std(ddof=1) / math.sqrt(len(rel))   # normal theory: the bootstrap is close
            assert low < rel.mean() < high and (high - low) / 2 == pytest.approx(half, rel=0.35)
        else:  # constrained range errors are half the unconstrained ones, run by run
            assert printed["pairs"] == str(RUNS)
            assert float(printed["mean range error ratio (9a)"]) == pytest.approx(0.5)
            assert float(printed["range error variance ratio (9b)"]) == pytest.approx(0.25)
            assert printed["9a 95% CI"] == "[0.5, 0.5]" and printed["9b 95% CI"] == "[0.25, 0.25]"
            # the mean |error| of errors halved run by run is halved too
            assert float(printed["mean abs range error ratio (9a_abs)"]) == pytest.approx(0.5)
            assert printed["9a_abs 95% CI"] == "[0.5, 0.5]"
    assert "gauss-newton, equality: intervals holding 1 (no difference shown at 95%): 9a 0 of 25, 9a_abs 0 of 25, " \
        "9b 0 of 25" in text
