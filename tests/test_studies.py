"""Issue 23's pieces beyond the claims' rules: the Monte Carlo draws per grid point, figure 9a
read as mean |error|, the paper's iteration under its own name, the claims table beside it, and
``ctma reproduce --studies`` (slow)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import constrained_tma as ctma
from constrained_tma.analysis.intervals import range_ratio_intervals
from constrained_tma.claims import base as claims_base
from constrained_tma.report.sections import claims_section
from constrained_tma.study.harness import sweep


def _fig8(draws: str, frequencies=(0.5, 2.0), runs=3):
    data = ctma.load_scenario("fig8").to_dict()
    data["sweep"] |= {"frequency": list(frequencies), "runs": runs, "draws": draws}
    return ctma.Scenario.from_dict(data)


def test_per_point_draws_give_each_frequency_its_own_phase():
    shared = sweep(_fig8("per-run"), ["gauss-newton"])
    own = sweep(_fig8("per-point"), ["gauss-newton"])
    for table, distinct in ((shared, 1), (own, 2)):
        phases = table.groupby("run")["phase_deg"].nunique()
        assert (phases == distinct).all()
        # the modes of one grid point still share its realization (the ratios compare like with like)
        assert (table.groupby(["run", "frequency"])["phase_deg"].nunique() == 1).all()
    # per-run is the default: the built-in fig8's rows are those of "per-run"
    assert ctma.load_scenario("fig8").sweep["draws"] == "per-run"


def test_figure_9a_read_as_mean_absolute_error():
    table = sweep(_fig8("per-point", frequencies=(1.0,), runs=6), ["gauss-newton"])
    intervals = range_ratio_intervals(table)
    ok = table[table["success"]]
    for mode in ("equality", "inequality"):
        pairs = ok[ok["mode"] == "unconstrained"].merge(ok[ok["mode"] == mode], on="run", suffixes=("_u", "_c"))
        expected = pairs["err_range_c"].abs().mean() / pairs["err_range_u"].abs().mean()
        got = intervals.loc[intervals["mode"] == mode, "abs_ratio"].item()
        assert got == pytest.approx(expected, rel=1e-12)
    figure = ctma.figures.draw_fig9a_abs(table, "gauss-newton")
    assert "mean |range error|" in figure.axes[0].get_ylabel()


def test_the_papers_iteration_is_gauss_newton_with_the_papers_options():
    from constrained_tma.solvers.gauss_newton.solver import PAPER_OPTIONS

    impl = ctma.solvers.get_solver("gauss-newton-paper")
    assert impl.defaults == {**ctma.solvers.get_solver("gauss-newton").defaults, **PAPER_OPTIONS}
    case = ctma.load_scenario("fig7").realize(frequency=1.0, amplitude=5e-3)
    for problem in case.modes.values():
        paper = ctma.solve(problem, "gauss-newton-paper")
        same = ctma.solve(problem, "gauss-newton", **PAPER_OPTIONS)
        assert paper.x.tobytes() == same.x.tobytes() and paper.status == same.status
        assert paper.solver == "gauss-newton-paper"
    # the paper's double-root equality slack: lambda at its cap on figure 7a's f_n = 1 (docs/solvers.md)
    assert ctma.solve(case.modes["equality"], "gauss-newton-paper").status == ctma.Status.INFEASIBLE


def test_claims_table_shows_the_papers_iteration_beside_the_default():
    rows = []
    for solver in ("gauss-newton", "gauss-newton-paper"):
        for f in np.geomspace(0.1, 10.0, 9):
            rows.append(dict(scenario="fig4", solver=solver, mode="unconstrained", frequency=f, amplitude=1e-3,
                             delay_std_s=0.0, run=0, success=True, est_speed=0.02, true_speed=0.01, true_range=80.0,
                             err_range=1.0, err_bearing=0.1, err_speed=0.01, err_course=1.0))
    lines = claims_section({"fig4": pd.DataFrame(rows)})
    text = "\n".join(lines)
    assert f"verdict, {claims_base.PAPER_ITERATION}" in text and "the paper's own iteration" in text
    assert "Measured with **gauss-newton** (the default estimator" in text


@pytest.mark.slow
def test_reproduce_with_studies_draws_and_reports_them(tmp_path, capsys):
    from constrained_tma.cli.main import main

    code = main(["reproduce", "--quick", "--studies", "--solver", "gauss-newton", "--out", str(tmp_path), "--quiet"])
    assert code == 0
    report = (tmp_path / "report.md").read_text()
    for heading in ("Speed errors up to rho delta = 2", "A wrong speed prior", "Noise and mismodelling together",
                    "Can the residuals reveal the mismodelling?", "Figure 8 with the draws per grid point"):
        assert heading in report
    for stem in ("large_distortion", "wrong_prior", "noise_mismodel", "consistency", "fig8_per_point",
                 "fig9a_abs_per_point", "fig9a_abs"):
        assert (tmp_path / f"{stem}.png").is_file() or list(tmp_path.glob(f"{stem}_*.png"))
