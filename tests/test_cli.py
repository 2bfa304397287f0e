"""The ``ctma`` command: output of solvers/solve/sweep/compare/figure, bad input, kill and resume."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import constrained_tma as ctma
from constrained_tma.study import storage
from constrained_tma.cli.main import main
from constrained_tma.solvers import REGISTRY
from test_report import parse_tables

FIG6 = resources.files("constrained_tma.scenarios").joinpath("fig6.toml").read_text()


def scenario_file(tmp_path: Path, lines: dict | None = None, name: str = "tiny.toml") -> Path:
    """fig6.toml with each text ``old`` of ``lines`` replaced by ``lines[old]``, written to tmp_path."""
    text = FIG6
    for old, new in (lines or {}).items():
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text)
    return path


INEQUALITY = 'label = "inequality"  # figure 6b: S_min = 0, S_max = 3 S_true\nspeed_min = 0.0\nspeed_max = 3.0'
TINY_GRID = {'frequency = { start = 0.1, stop = 10.0, num = 61, spacing = "log" }': "frequency = [0.5, 1.0, 2.0]",
             "samples = 100": "samples = 30"}


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_solvers_lists_every_registered_name(capsys):
    code, out, _ = run_cli(capsys, "solvers")
    assert code == 0
    listed = [line.split()[0] for line in out.splitlines()[2:]]
    assert listed == list(REGISTRY)


def test_solve_prints_every_mode_and_json_matches_the_api(capsys):
    code, out, _ = run_cli(capsys, "solve", "fig6", "--frequency", "2", "--amplitude", "0.001")
    assert code == 0
    for mode in ("unconstrained", "equality", "inequality"):
        assert mode in out
    assert "truth" in out and "SUCCESS" in out
    code, out, _ = run_cli(capsys, "solve", "fig6", "--frequency", "2", "--amplitude", "0.001", "--json")
    rows = json.loads(out)
    assert [r["mode"] for r in rows] == ["unconstrained", "equality", "inequality"]
    case = ctma.load_scenario("fig6").realize(2.0, 0.001, seed=np.random.SeedSequence([0, 0]))
    for row in rows:
        res = ctma.solve(case.modes[row["mode"]], "gauss-newton")
        assert [row["x_rx"], row["x_ry"], row["x_vx"], row["x_vy"]] == pytest.approx(res.x, rel=1e-12, abs=0)
        assert row["err_speed"] == pytest.approx(ctma.errors(res.x, case.truth, case.problem)["speed"], rel=1e-9)
        assert row["iterations"] == res.iterations and row["status"] == res.status.name


def test_sweep_then_figure_from_its_table(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    scn = scenario_file(tmp_path, lines=TINY_GRID)
    out = tmp_path / "fig6.parquet"
    code, stdout, _ = run_cli(capsys, "sweep", scn, "--out", out, "--workers", "1", "--quiet")
    assert code == 0 and "9 rows" in stdout
    table = storage.read_table(out)
    assert len(table) == 9 and set(table["scenario"]) == {"fig6"}
    png = tmp_path / "fig6a.png"
    code, _, err = run_cli(capsys, "figure", "fig6a", "--from", out, "--out", png)
    assert code == 0, err
    assert png.stat().st_size > 0


def test_a_programming_error_in_a_sweep_is_one_line_and_exit_1(tmp_path, capsys, monkeypatch):
    from constrained_tma.study import harness

    def broken(problems, solver, **options):
        raise TypeError("unsupported operand type(s) for +: 'float' and 'NoneType'")

    monkeypatch.setattr(harness, "solve_batch", broken)
    scn = scenario_file(tmp_path, lines=TINY_GRID)
    code, stdout, err = run_cli(capsys, "sweep", scn, "--out", tmp_path / "fig6.parquet", "--workers", "1", "--quiet")
    assert code == 1 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert err.startswith("ctma: internal error: TypeError: unsupported operand") and "saved" in err


def test_figure_selects_one_noise_level(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    grid = {**TINY_GRID, "runs = 1": "runs = 2\ndelay_std_s = [1e-5, 5e-5]"}
    scn = scenario_file(tmp_path, lines=grid)
    out = tmp_path / "fig6.parquet"
    assert run_cli(capsys, "sweep", scn, "--out", out, "--workers", "1", "--quiet")[0] == 0
    png = tmp_path / "fig4.png"
    code, _, err = run_cli(capsys, "figure", "fig4", "--from", out, "--out", png)
    assert code == 2 and "2 noise levels" in err and len(err.strip().splitlines()) == 1
    code, _, err = run_cli(capsys, "figure", "fig4", "--from", out, "--delay-std", "5e-5", "--out", png)
    assert code == 0, err
    assert png.stat().st_size > 0
    code, _, err = run_cli(capsys, "figure", "fig4", "--from", out, "--delay-std", "3e-5", "--out", png)
    assert code == 2 and "--delay-std 3e-05: not in the table (it holds 1e-05, 5e-05)" in err


USER_MODES = {INEQUALITY: 'label = "speed+course"\nspeed = [0.0, 2.0]\ncourse_deg = [-10.0, 10.0]\n\n'
              '[[constraint]]\nlabel = "near"\nrange = [0.9, 1.1]\nreference_time_s = 6.0\nknown_side = true',
              'label = "equality"    # figure 6a: S_min = S_max = S_true': 'label = "fixed"'}


def test_user_modes_solve_sweep_and_draw_their_ratio_figure(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    scn = scenario_file(tmp_path, lines={**TINY_GRID, **USER_MODES}, name="user.toml")
    code, out, err = run_cli(capsys, "solve", scn, "--frequency", "2")
    assert code == 0, err
    # fig6's truth: speed 0.01 L/s on course 045, range 80 L; the modes print their absolute bounds
    assert "speed+course: speed in [0, 0.02] L/s; course in [35, 55] deg" in out
    assert "near: range_at(6) in [72, 88] L; known side: offset_at(0) >= 0 L" in out
    out_table = tmp_path / "user.parquet"
    assert run_cli(capsys, "sweep", scn, "--out", out_table, "--workers", "1", "--quiet")[0] == 0
    table = storage.read_table(out_table)
    assert set(table["mode"]) == {"unconstrained", "fixed", "speed+course", "near"}
    assert set(table.loc[table["mode"] == "unconstrained", "constraints"]) == {""}
    png = tmp_path / "ratio.png"
    code, stdout, err = run_cli(capsys, "figure", "ratio", "--from", out_table, "--mode", "speed+course", "--out", png)
    assert code == 0 and stdout.strip() == str(png) and png.stat().st_size > 0, err
    code, _, err = run_cli(capsys, "figure", "ratio", "--from", out_table, "--out", png)
    assert code == 2 and "pick one of ['fixed', 'speed+course', 'near']" in err and len(err.strip().splitlines()) == 1
    code, _, err = run_cli(capsys, "figure", "ratio", "--from", out_table, "--mode", "nope", "--out", png)
    assert code == 2 and "no rows of constrained mode 'nope'" in err
    code, _, err = run_cli(capsys, "figure", "fig6a", "--from", out_table, "--out", png)
    assert code == 2 and "mode 'equality'" in err and "ctma figure ratio --mode LABEL" in err
    code, _, err = run_cli(capsys, "figure", "fig6a", "--from", out_table, "--mode", "near", "--out", png)
    assert code == 2 and "ctma figure ratio --mode near" in err
    code, _, err = run_cli(capsys, "figure", "ratio", "--out", png)
    assert code == 2 and "--scenario" in err
    # Without a table: the ratio figure sweeps the scenario given.
    fresh = tmp_path / "fresh.png"
    code, _, err = run_cli(capsys, "figure", "ratio", "--scenario", scn, "--mode", "near", "--out", fresh,
                           "--workers", "1", "--quiet")
    assert code == 0 and fresh.stat().st_size > 0, err
    code, out, err = run_cli(capsys, "compare", scn, "--solver", "gauss-newton", "--workers", "1", "--quiet")
    assert code == 0, err
    assert any(line.split()[:2] == ["gauss-newton", "near"] and line.endswith("known side: offset_at(0) >= 0 L")
               for line in out.splitlines())


def test_compare_prints_one_line_per_solver_and_mode(tmp_path, capsys):
    solvers = [s for s in ("gauss-newton", "scipy-slsqp") if s in ctma.available_solvers()]
    scn = scenario_file(tmp_path, lines=TINY_GRID)
    code, out, err = run_cli(capsys, "compare", scn, "--solver", ",".join(solvers), "--workers", "1")
    assert code == 0, err
    lines = [line.split() for line in out.splitlines()[3:]]
    assert {(line[0], line[1]) for line in lines} == {(s, m) for s in solvers
                                                      for m in ("unconstrained", "equality", "inequality")}


# -- summaries and notes (issue 24) ---------------------------------------------------------
def _failed_statuses(table) -> str:
    """The failed rows' statuses as the summaries give them, counted here: most frequent first,
    ties by name."""
    counts = {}
    for row in table.to_dict("records"):
        if not row["success"]:
            counts[row["status"]] = counts.get(row["status"], 0) + 1
    return ", ".join(f"{n} {status}" for status, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def test_failure_summaries_count_each_status():
    from constrained_tma.cli.text import failed_text, status_counts

    table = pd.DataFrame({"success": [False] * 12 + [True] * 3 + [False] * 4 + [False, False],
                          "status": ["DIVERGED"] * 12 + ["SUCCESS"] * 3 + ["RANK_DEFICIENT"] * 4
                          + ["NUMERICAL_ERROR", "INFEASIBLE"]})
    assert status_counts(table) == _failed_statuses(table) == \
        "12 DIVERGED, 4 RANK_DEFICIENT, 1 INFEASIBLE, 1 NUMERICAL_ERROR"
    assert failed_text(table) == "18 (12 DIVERGED, 4 RANK_DEFICIENT, 1 INFEASIBLE, 1 NUMERICAL_ERROR)"
    ok = table[table["success"]]
    assert status_counts(ok) == "" and failed_text(ok) == "0"


def test_sweep_summary_names_the_failed_statuses(tmp_path, capsys):
    scn = scenario_file(tmp_path, lines=TINY_GRID)
    out = tmp_path / "fig6.parquet"
    # one iteration: the solves stop before they converge, so that rows fail
    code, stdout, err = run_cli(capsys, "sweep", scn, "--out", out, "--option", "max_iterations=1",
                                "--workers", "1", "--quiet")
    assert code == 0, err
    table = storage.read_table(out)
    failed = int((~table["success"]).sum())
    assert failed > 0
    assert f"fig6: {len(table)} rows ({failed} failed: {_failed_statuses(table)}) for gauss-newton" in stdout
    code, stdout, err = run_cli(capsys, "sweep", scn, "--out", tmp_path / "ok.parquet", "--workers", "1", "--quiet")
    assert code == 0 and "fig6: 9 rows (0 failed) for gauss-newton" in stdout, err


def test_skipped_modes_are_quoted_so_a_comma_in_a_label_reads_as_one(tmp_path, capsys):
    if "scipy-lsq" not in ctma.available_solvers():
        pytest.skip("needs scipy-lsq, which refuses the speed bounds")
    comma = 'label = "bounded, wide"\nspeed_min = 0.0\nspeed_max = 3.0'
    scn = scenario_file(tmp_path, lines={**TINY_GRID, INEQUALITY: comma})
    code, _, err = run_cli(capsys, "sweep", scn, "--solver", "scipy-lsq", "--out", tmp_path / "t.parquet",
                           "--workers", "1", "--quiet")
    assert code == 0, err
    assert "note: fig6: scipy-lsq skips mode(s) 'equality', 'bounded, wide': " in err


# -- bad input ------------------------------------------------------------------------------
def _closed_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


BAD_FILES = {  # name -> (replacement lines in fig6.toml, text the message must contain)
    "malformed-toml": ({"[sampling]": "[sampling"}, "malformed TOML"),
    "unknown-key": ({"samples = 100": "samples = 100\nsamplez = 3"}, "[sampling] samplez: unknown key"),
    "smin-above-smax": ({"speed_min = 1.0": "speed_min = 2.0"}, "S_min > S_max"),
    "too-few-samples": ({"samples = 100": "samples = 2"}, "[sampling] samples = 2: must be >= 3"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_scenario_file_is_one_line_naming_the_file(tmp_path, capsys, case):
    lines, expected = BAD_FILES[case]
    path = scenario_file(tmp_path, name=f"{case}.toml", lines=lines)
    code, out, err = run_cli(capsys, "solve", path)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert str(path) in err and expected in err


BAD_CONSTRAINT_FILES = {  # name -> (the second [[constraint]] table's keys, key named, text the message must contain)
    "both-speed-forms": ("speed = [0.0, 3.0]\nspeed_max = 3.0", "speed", "not both"),
    "speed-lo-above-hi": ("speed = [3.0, 0.0]", "speed", "speed = [3.0, 0.0]: needs lo <= hi"),
    "speed-not-a-list": ('speed = "fast"', "speed", "speed = 'fast': expected a list of two numbers"),
    "course-three-numbers": ("course_deg = [-10.0, 0.0, 10.0]", "course_deg", "expected a list of two numbers"),
    "course-too-wide": ("course_deg = [-190.0, 180.0]", "course_deg", "370 deg wide; at most 360"),
    "bearing-lo-above-hi": ("bearing_deg = [1.0, -1.0]", "bearing_deg", "needs lo <= hi"),
    "range-negative": ("range = [-1.0, inf]", "range", "range = [-1.0, inf]: must be >= 0"),
    "range-inf-below": ("range = [-inf, 2.0]", "range", "only the upper end may be inf"),
    "reference-not-a-sample": ("range = [0.5, inf]\nreference_time_s = 10.0", "reference_time_s",
                               "reference_time_s = 10.0: not a sample time k T (T = 6 s, k = 0..99)"),
    "reference-without-range": ("speed = [0.0, 3.0]\nreference_time_s = 6.0", "reference_time_s",
                                "applies to range and bearing_deg bounds only"),
    "known-side-not-bool": ('known_side = "yes"', "known_side", "known_side = 'yes': expected true or false"),
    "unknown-key": ("speed = [0.0, 3.0]\nheading_deg = [0.0, 1.0]", "heading_deg", "unknown key"),
    "bounds-nothing": ("", None, "bounds nothing"),
}


@pytest.mark.parametrize("case", list(BAD_CONSTRAINT_FILES))
def test_malformed_constraint_is_one_line_naming_file_table_and_key(tmp_path, capsys, case):
    table, key, expected = BAD_CONSTRAINT_FILES[case]
    path = scenario_file(tmp_path, name=f"{case}.toml", lines={INEQUALITY: f'label = "inequality"\n{table}'})
    code, out, err = run_cli(capsys, "solve", path)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    where = f"{path}: [constraint] #2 ('inequality')" + (f" {key}" if key else ":")
    assert where in err and expected in err, err


@pytest.mark.parametrize("argv, expected", [
    (["solve", "nope"], "unknown scenario 'nope'"),
    (["sweep", "fig6", "--solver", "nope", "--quiet"], "unknown solver 'nope'"),
    (["solve", "fig6", "--solver", "nope"], "unknown solver 'nope'"),
    (["figure", "fig42"], "unknown figure 'fig42'"),
    (["sweep", "fig6", "--workers", "0"], "argument --workers: must be an integer >= 1, got '0'"),
    (["solve", "fig6", "--frequency", "-1"], "argument --frequency: must be >= 0, got '-1'"),
    (["sweep", "fig6", "--out", "table.txt", "--workers", "1"], ".parquet or .csv"),
    (["solve"], "the following arguments are required: scenario"),
])
def test_bad_arguments_are_one_line_and_exit_2(capsys, tmp_path, monkeypatch, argv, expected):
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(capsys, *argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert expected in err and "Traceback" not in err


def test_unreachable_dask_address_is_one_line_and_exit_2(tmp_path, capsys):
    pytest.importorskip("distributed", reason="the Dask executor needs the [dask] extra: pip install 'constrained-tma[dask]'")
    address = f"tcp://127.0.0.1:{_closed_port()}"
    code, out, err = run_cli(capsys, "sweep", "fig6", "--dask", address, "--dask-timeout", "0.5",
                             "--out", tmp_path / "t.parquet", "--quiet")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "cannot reach the Dask scheduler" in err and address in err


def test_changed_scenario_under_the_same_out_is_refused(tmp_path, capsys):
    out = tmp_path / "t.parquet"
    assert run_cli(capsys, "sweep", scenario_file(tmp_path, lines=TINY_GRID), "--out", out, "--workers", "1")[0] == 0
    changed = scenario_file(tmp_path, lines={**TINY_GRID, "samples = 100": "samples = 31"})
    code, _, err = run_cli(capsys, "sweep", changed, "--out", out, "--workers", "1")
    assert code == 2 and "different set-up" in err and "samples" in err


def test_module_entry_point_exits_2_without_traceback(tmp_path):
    # cwd outside the checkout: its bare constrained_tma/ folder must not shadow the installed package.
    proc = subprocess.run([sys.executable, "-m", "constrained_tma", "solve", "no-such-scenario"],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()] and "unknown scenario" in proc.stderr


# -- kill and resume ------------------------------------------------------------------------
def test_sweep_killed_midway_resumes_to_the_uninterrupted_table(tmp_path, capsys):
    """SIGKILL a CLI sweep once some parts exist; the rerun completes it, no row lost or doubled."""
    lines = {'frequency = { start = 0.1, stop = 10.0, num = 61, spacing = "log" }':
             'frequency = { start = 0.1, stop = 10.0, num = 24, spacing = "log" }',
             "runs = 1": "runs = 2", "samples = 100": "samples = 40"}
    scn = scenario_file(tmp_path, lines=lines)
    total_batches = 24 * 2
    out = tmp_path / "killed.parquet"
    args = ["sweep", str(scn), "--out", str(out), "--workers", "1", "--batch-size", "1", "--quiet"]
    # A session of its own, so the kill reaches the sweep and nothing else.
    proc = subprocess.Popen([sys.executable, "-m", "constrained_tma.cli.main", *args], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=tmp_path)
    parts_dir = tmp_path / "killed.parquet.parts"
    try:
        deadline = time.monotonic() + 120
        while len(list(parts_dir.glob("part-*.parquet"))) < 3:
            assert proc.poll() is None, f"sweep ended before it could be killed: {proc.stderr.read()}"
            assert time.monotonic() < deadline, "no part files appeared"
            time.sleep(0.005)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    saved = len(list(parts_dir.glob("part-*.parquet")))
    assert 3 <= saved < total_batches and not out.exists()

    assert main(args) == 0
    capsys.readouterr()
    reference = tmp_path / "reference.parquet"
    assert main([*args[:3], str(reference), *args[4:]]) == 0
    resumed, expected = storage.read_table(out), storage.read_table(reference)
    assert len(resumed) == 24 * 2 * 3 and not resumed.duplicated(list(storage.KEY)).any()
    pd.testing.assert_frame_equal(resumed.drop(columns="solve_time"), expected.drop(columns="solve_time"),
                                  check_exact=True)


def test_reproduce_quick_writes_tables_figures_and_report(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out = tmp_path / "results"
    code, stdout, err = run_cli(capsys, "reproduce", "--quick", "--solver", "gauss-newton", "--out", out,
                                "--workers", "1", "--quiet")
    assert code == 0, err
    names = {"fig4", "fig5", "fig6", "fig7", "fig8", "crlb", "maneuver", "large_distortion"}   # figures and claims
    assert {p.stem for p in out.glob("*.parquet")} == names
    assert (out / "report.md").is_file()
    assert {p.stem.split("_")[0] for p in out.glob("*.png")} >= {"fig4", "fig6a", "fig8", "fig9b", "efficiency"}
    fig8 = storage.read_table(out / "fig8.parquet")
    assert fig8["frequency"].nunique() == 9 and fig8["run"].nunique() == 5
    assert "gauss-newton" in stdout and "share" in stdout
    assert storage.read_provenance(out / "fig8.parquet")["scenario"]["sweep"]["runs"] == 5
    assert not list(out.glob("*.parts"))  # finished: each table holds its rows and provenance
    report = (out / "report.md").read_text()
    headers = [list(table[0]) for table in parse_tables(report) if table]
    assert "## Paper claims" in report and ["#", "claim", "paper", "measured", "verdict"] in headers
    assert "### Monte Carlo uncertainty" in report


def test_reproduce_into_a_folder_reports_every_solver_it_holds(tmp_path, capsys, monkeypatch):
    pytest.importorskip("matplotlib")
    from constrained_tma import figures

    drawn = []  # what reproduce asks the figures for (drawing itself is tested in test_figures)
    monkeypatch.setattr(figures, "save_figures", lambda table, out_dir, solvers=None, **kw:
                        drawn.append((set(table["solver"]), list(solvers))) or [])
    out = tmp_path / "results"
    args = ["reproduce", "--quick", "--solver", "gauss-newton", "--out", out, "--workers", "1", "--quiet"]
    assert run_cli(capsys, *args)[0] == 0
    # Rows of another solver already in the store (as an earlier run with --solver sqp-box leaves them):
    # copied from gauss-newton's, so no solver runs; the rerun with --solver gauss-newton solves nothing.
    for name in ("fig6", "fig8"):
        rows = storage.read_table(out / f"{name}.parquet").assign(solver="sqp-box")
        (out / f"{name}.parquet.parts").mkdir()
        rows.to_parquet(out / f"{name}.parquet.parts" / "part-99999999999999999999-1.parquet", index=False)
    code, stdout, err = run_cli(capsys, *args)
    assert code == 0, err
    assert "also holds rows of sqp-box" in err
    report = (out / "report.md").read_text()
    for name in ("fig6", "fig8"):
        text = report[report.index(f"## Scenario `{name}`"):]
        text = text[:text.find("\n## ", 1)]
        assert "solvers: gauss-newton, sqp-box" in text
    headers = [list(table[0]) for table in parse_tables(report) if table]
    assert "Verdicts by solver" in report and ["#", "gauss-newton", "sqp-box"] in headers
    assert drawn == [({"gauss-newton"}, ["gauss-newton"]), ({"gauss-newton", "sqp-box"}, ["gauss-newton", "sqp-box"])]
    assert set(storage.read_table(out / "fig6.parquet")["solver"]) == {"gauss-newton", "sqp-box"}


def test_reproduce_draws_the_figures_with_a_process_per_core(monkeypatch):
    # The figures are independent files: reproduce draws them with --workers processes,
    # by default one per core this process may use (with --dask too: this machine's).
    from constrained_tma.cli import main as cli, reproduce
    from constrained_tma.study.executors import cores

    parser = cli.build_parser()
    assert reproduce._figure_workers(parser.parse_args(["reproduce", "--workers", "3"])) == 3
    assert reproduce._figure_workers(parser.parse_args(["reproduce"])) == len(os.sched_getaffinity(0)) == cores()
    assert reproduce._figure_workers(parser.parse_args(["reproduce", "--dask", "local"])) == cores()


def test_reproduce_passes_the_worker_count_to_the_figures(tmp_path, capsys, monkeypatch):
    pytest.importorskip("matplotlib")
    from constrained_tma import figures

    asked = []
    monkeypatch.setattr(figures, "save_figures", lambda *a, workers=1, **kw: asked.append(workers) or [])
    out = tmp_path / "results"
    code, stdout, err = run_cli(capsys, "reproduce", "--quick", "--solver", "gauss-newton", "--out", out,
                                "--workers", "1", "--quiet")
    assert code == 0, err
    assert asked == [1]
    assert "figures" in stdout.splitlines()[-1] and "sweeps" in stdout.splitlines()[-1]
    # the per-scenario summary: rows, wall time, and the failed rows by status (from the tables here)
    lines = stdout.splitlines()
    assert lines[0].split() == ["scenario", "rows", "wall", "time", "[s]", "failed", "(by", "status)"]
    for name in ("fig4", "fig5", "fig6", "fig7", "fig8", "crlb", "maneuver"):
        table = storage.read_table(out / f"{name}.parquet")
        failed = int((~table["success"]).sum())
        cell = f"{failed} ({_failed_statuses(table)})" if failed else "0"
        (line,) = [line for line in lines if line.split()[:1] == [name]]
        assert line.split()[1] == str(len(table)) and line.rstrip().endswith(f" {cell}"), line


def test_import_from_the_checkout_root_maps_solvers_and_scenarios():
    """Python started in the checkout root imports the source folder ahead of an installed copy;
    its solvers/ and scenarios/ are mapped as constrained_tma.solvers / .scenarios there too."""
    root = Path(__file__).resolve().parent.parent
    code = ("import constrained_tma as c, constrained_tma.solvers as s; "
            "print(c.__file__, s.__file__, c.available_solvers()[0], c.load_scenario('fig6').name)")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, env=env,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    package, solvers_init, first, name = done.stdout.split()
    assert Path(package).resolve() == root / "constrained_tma" / "__init__.py"   # the source folder
    assert Path(solvers_init).resolve() == root / "solvers" / "__init__.py"
    assert (first, name) == ("gauss-newton", "fig6")
