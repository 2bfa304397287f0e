"""report.md: the numbers in its tables, parsed back, equal those recomputed here from the rows."""

from __future__ import annotations

import math
import os
import statistics
import sys

import numpy as np
import pandas as pd
import pytest

from constrained_tma import report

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


def parse_tables(markdown: str) -> list[list[dict[str, str]]]:
    """Every markdown table in ``markdown`` as a list of {header: cell} rows."""
    tables, block = [], []
    for line in [*markdown.splitlines(), ""]:
        if line.startswith("|"):
            block.append([cell.strip() for cell in line.strip().strip("|").split(" | ")])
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
                "max violation (L/s)": max(r["max_violation"] for r in ok),
                **{f"RMS {p} ({u})": math.sqrt(sum(r[f"err_{p}"] ** 2 for r in ok) / len(ok))
                   for p, u in PARAMS.items()},
                "max cost gap": max(gaps), "gaps > 1e-06": sum(g > 1e-6 for g in gaps),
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
    assert accuracy[("beta", "equality")]["gaps > 1e-06"] == str(len(FREQUENCIES))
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


def test_shifted_geometric_mean_closed_form():
    # exp(mean(ln(t + 10))) - 10 for t = 0, 30: sqrt(10 * 40) - 10 = 10
    assert report.shifted_geometric_mean([0.0, 30.0], 10.0) == pytest.approx(10.0)
    assert math.isnan(report.shifted_geometric_mean([], 10.0))


def test_cost_gaps_are_nan_for_failed_rows():
    table = synthetic_table()
    gaps = report.cost_gaps(table)
    assert gaps[~table["success"]].isna().all() and (gaps[table["success"]] >= 0).all()


def test_markdown_table_cells():
    frame = pd.DataFrame({"name": ["a|b", "c"], "value": [1.234567, np.nan], "count": [3, 4]})
    lines = report.markdown_table(frame).splitlines()
    assert lines[0] == "| name | value | count |"
    assert lines[1] == "|:---|---:|---:|"
    assert lines[2] == "| a\\|b | 1.235 | 3 |"
    assert lines[3] == "| c | n/a | 4 |"
