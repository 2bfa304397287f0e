"""The ``ctma`` command on bad input and at its edges: numbers checked as parsed, ``--option``,
output names that cannot leave the output folder, a closed pipe, SIGTERM, ``scenarios`` and
``--version`` (issue 10)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

import constrained_tma as ctma
from constrained_tma.study import storage
from constrained_tma.cli.main import main
from constrained_tma.cli.options import option_pair, safe_file_stem, solver_options
from constrained_tma.scenario import builtin_scenarios

FIG6 = resources.files("constrained_tma.scenarios").joinpath("fig6.toml").read_text()
TINY_GRID = {'frequency = { start = 0.1, stop = 10.0, num = 61, spacing = "log" }': "frequency = [0.5, 2.0]",
             "samples = 100": "samples = 30"}


def scenario_file(path: Path, lines: dict | None = None) -> Path:
    text = FIG6
    for old, new in (lines or {}).items():
        assert old in text, old
        text = text.replace(old, new)
    path.write_text(text)
    return path


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def ctma_process(*argv, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "constrained_tma", *map(str, argv)], text=True, **kw)


# -- malformed input: exit 2, one line, no traceback --------------------------------------
MALFORMED = {  # id -> (argv, text the one line must contain); {dir}, {csv}, {junk} are filled in
    "seed-negative": (["solve", "fig6", "--seed", "-1"], "argument --seed: must be an integer >= 0, got '-1'"),
    "seed-fraction": (["solve", "fig6", "--seed", "1.5"], "argument --seed: expected an integer >= 0, got '1.5'"),
    "seed-word": (["solve", "fig6", "--seed", "abc"], "argument --seed"),
    "run-negative": (["solve", "fig6", "--run", "-1"], "argument --run: must be an integer >= 0"),
    "frequency-huge": (["solve", "fig6", "--frequency", "1e15"], "--frequency 1e+15: must be at most N/2 = 50"),
    "frequency-above-half-n": (["solve", "fig6", "--frequency", "50.5"], "--frequency 50.5: must be at most N/2"),
    "frequency-nan": (["solve", "fig6", "--frequency", "nan"], "argument --frequency: must be a finite number"),
    "frequency-inf": (["solve", "fig6", "--frequency", "inf"], "argument --frequency: must be a finite number"),
    "frequency-negative": (["solve", "fig6", "--frequency", "-1"], "argument --frequency: must be >= 0, got '-1'"),
    "amplitude-nan": (["solve", "fig6", "--amplitude", "nan"], "argument --amplitude: must be a finite number"),
    "amplitude-word": (["solve", "fig6", "--amplitude", "big"], "argument --amplitude: expected a number"),
    "solver-comma": (["sweep", "fig6", "--solver", ","], "argument --solver: expected solver names"),
    "solver-empty": (["sweep", "fig6", "--solver", ""], "argument --solver: expected solver names"),
    "solver-double-comma": (["compare", "fig6", "--solver", "gauss-newton,,ipopt"], "argument --solver"),
    "solver-blank": (["solve", "fig6", "--solver", " , "], "argument --solver"),
    "solver-second-empty": (["sweep", "fig6", "--solver", "gauss-newton", "--solver", ","], "argument --solver"),
    "reproduce-solver-empty": (["reproduce", "--solver", ""], "argument --solver"),
    "dask-timeout-nan": (["sweep", "fig6", "--dask-timeout", "nan"], "argument --dask-timeout: must be a finite"),
    "dask-timeout-negative": (["sweep", "fig6", "--dask-timeout", "-1"], "argument --dask-timeout: must be > 0"),
    "dask-timeout-zero": (["compare", "fig6", "--dask-timeout", "0"], "argument --dask-timeout: must be > 0"),
    "workers-zero": (["sweep", "fig6", "--workers", "0"], "argument --workers: must be an integer >= 1, got '0'"),
    "workers-negative": (["compare", "fig6", "--workers", "-3"], "argument --workers"),
    "workers-word": (["sweep", "fig6", "--workers", "two"], "argument --workers: expected an integer"),
    "reproduce-workers-zero": (["reproduce", "--workers", "0"], "argument --workers"),
    "batch-size-zero": (["sweep", "fig6", "--batch-size", "0"], "argument --batch-size: must be an integer >= 1"),
    "batch-size-fraction": (["compare", "fig6", "--batch-size", "1.5"], "argument --batch-size"),
    "delay-std-nan": (["figure", "fig6a", "--delay-std", "nan"], "argument --delay-std: must be a finite"),
    "delay-std-negative": (["figure", "fig6a", "--delay-std=-1e-5"], "argument --delay-std: must be >= 0"),
    "option-unknown": (["solve", "fig6", "--option", "foo=1"], "--option foo: no selected solver has this option"),
    "option-other-solvers": (["solve", "fig6", "--option", "hessian=exact"], "valid: gauss-newton: x0, curvature"),
    "option-no-equals": (["solve", "fig6", "--option", "tol"], "argument --option: expected KEY=VALUE"),
    "option-no-key": (["solve", "fig6", "--option", "=1"], "argument --option: expected KEY=VALUE"),
    "option-no-value": (["sweep", "fig6", "--option", "rtol="], "argument --option: expected KEY=VALUE"),
    "option-bad-toml": (["solve", "fig6", "--option", "rtol=[1,"], "rtol: '[1,' is not a TOML value"),
    "option-wrong-type": (["solve", "fig6", "--option", "curvature=1"], "solver 'gauss-newton' expects bool"),
    "option-fraction-for-int": (["solve", "fig6", "--option", "max_iterations=1.5"], "expects int (default 50)"),
    "option-iterations-zero": (["solve", "fig6", "--option", "max_iterations=0"],
                               "--option for gauss-newton: solver 'gauss-newton': max_iterations must be a positive integer, got 0"),
    "scenario-directory": (["solve", "{dir}"], "is a directory, not a scenario file"),
    "table-csv-of-other-columns": (["figure", "fig6a", "--from", "{csv}"], "not a sweep table"),
    "table-text-named-parquet": (["figure", "fig6a", "--from", "{junk}"], "not a sweep table"),
    "unknown-flag": (["sweep", "fig6", "--frequency", "2"], "unrecognized arguments: --frequency 2"),
    "no-command": ([], "ctma: error: a command is required: scenarios, solvers, solve, sweep, figure, compare, "
                       "reproduce, benchmark, hard-set, estimate, record (see ctma --help)"),
    "seed-beyond-int64": (["solve", "fig6", "--seed", str(2**70)], "argument --seed: must be an integer <= 2**63 - 1"),
    "seed-2-63": (["solve", "fig6", "--seed", str(2**63)], "argument --seed: must be an integer <= 2**63 - 1"),
    "run-2-64": (["solve", "fig6", "--run", str(2**64)], "argument --run: must be an integer <= 2**63 - 1"),
    "workers-2-70": (["sweep", "fig6", "--workers", str(2**70)], "argument --workers: must be an integer <= 1024"),
    "workers-above-cap": (["compare", "fig6", "--workers", "1025"], "argument --workers: must be an integer <= 1024"),
    "batch-size-2-70": (["sweep", "fig6", "--batch-size", str(2**70)], "argument --batch-size: must be an integer <="),
    "dask-timeout-huge": (["sweep", "fig6", "--dask-timeout", "1e300"],
                          "argument --dask-timeout: must be at most 86400 seconds (one day), got '1e300'"),
    "option-x0-word": (["solve", "fig6", "--option", "x0=abc"], "--option for gauss-newton: x0 must be 4 finite numbers"),
    "option-x0-strings": (["solve", "fig6", "--option", 'x0=[1, "a", 2, 3]'], "x0 must be 4 finite numbers"),
    "figure-out-folder": (["figure", "fig6a", "--from", "{csv}", "--out", "{dir}"], "is a folder; give an image file"),
    "figure-out-no-suffix": (["figure", "fig6a", "--from", "{csv}", "--out", "f"],
                             "--out f: expected an image file ending in .png, .svg, .pdf"),
    "figure-out-other-suffix": (["figure", "fig6a", "--out", "f.txt"], "--out f.txt: expected an image file"),
    "figure-from-and-scenario": (["figure", "fig6a", "--from", "{csv}", "--scenario", "fig7"],
                                 "give --from TABLE or --scenario NAME_OR_TOML, not both"),
}


@pytest.fixture
def inputs(tmp_path, monkeypatch):
    """A directory, a CSV of other columns and a text file named .parquet, in a fresh cwd."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "folder").mkdir()
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    (tmp_path / "junk.parquet").write_text("not parquet\n")
    return {"dir": str(tmp_path / "folder"), "csv": str(tmp_path / "other.csv"),
            "junk": str(tmp_path / "junk.parquet")}


def _argv(case, inputs):
    argv, expected = MALFORMED[case]
    return [a.format(**inputs) for a in argv], expected.format(**inputs)


def test_there_are_at_least_30_malformed_inputs():
    assert len(MALFORMED) >= 30


@pytest.mark.parametrize("case", list(MALFORMED))
def test_malformed_input_is_one_line_and_exit_2(capsys, inputs, case):
    argv, expected = _argv(case, inputs)
    code, out, err = run_cli(capsys, *argv)
    assert code == 2 and out == "", err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert expected in err, err
    if case == "table-csv-of-other-columns":
        assert inputs["csv"] in err and "Error" not in err   # names the file, not pandas' exception


def test_malformed_input_through_the_entry_point(inputs):
    """The same lines from a real ``python -m constrained_tma`` process, run side by side."""
    cases = ["seed-negative", "frequency-huge", "solver-comma", "dask-timeout-nan", "workers-zero",
             "option-unknown", "scenario-directory", "table-csv-of-other-columns"]
    procs = {case: ctma_process(*_argv(case, inputs)[0], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for case in cases}
    for case, proc in procs.items():
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 2 and out == "", (case, err)
        assert len(err.splitlines()) == 1 and "Traceback" not in err and _argv(case, inputs)[1] in err, (case, err)


# -- output paths stay in the output folder -----------------------------------------------
@pytest.mark.parametrize("name, stem", [
    ("fig6", "fig6"), ("../escaped", "_escaped"), ("/abs/path", "_abs_path"), ("a b:c", "a_b_c"),
    ("südwest", "s_dwest"), ("..\\up", "_up"), (".hidden", "hidden"), ("a..b", "a..b"), ("x-1_y.z", "x-1_y.z"),
])
def test_safe_file_stem_replaces_every_unsafe_character(name, stem):
    assert safe_file_stem(name) == stem
    assert Path(stem).name == stem and stem not in ("", ".", "..")


@pytest.mark.parametrize("name", ["", "..", "/", "...", "ü"])
def test_safe_file_stem_refuses_a_name_with_nothing_left(name):
    with pytest.raises(ValueError, match="no usable file name"):
        safe_file_stem(name)


def _files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*")}


@pytest.mark.parametrize("name", ["../escaped", "ABSOLUTE", "odd name: ü/ß", "..", "a\\..\\b"])
def test_sweep_output_never_leaves_the_output_folder(tmp_path, capsys, monkeypatch, name):
    name = str(tmp_path / "abs" / "escaped") if name == "ABSOLUTE" else name
    scn = scenario_file(tmp_path / "scn.toml", {**TINY_GRID, 'name = "fig6"': f"name = {json.dumps(name)}"})
    out_dir = tmp_path / "work" / "out"
    out_dir.mkdir(parents=True)
    monkeypatch.chdir(out_dir)
    before = _files(tmp_path)
    code, _, err = run_cli(capsys, "sweep", scn, "--workers", "1", "--quiet")
    # ".." has nothing left and is refused; the others are written under a sanitized name (unless
    # the scenario loader refuses the name itself): either way nothing lands outside out_dir.
    assert code == (2 if name == ".." else code) and code in (0, 2), err
    if code == 2:
        assert len(err.splitlines()) == 1 and "name" in err and _files(tmp_path) == before, err
        return
    assert f"note: scenario name {name!r} is written as " in err
    written = _files(tmp_path) - before
    assert written and all(out_dir in p.parents for p in written), written
    tables = [p for p in written if p.suffix == ".parquet" and p.parent == out_dir]
    assert len(tables) == 1 and len(storage.read_table(tables[0])) == 2 * 3


# -- --option --------------------------------------------------------------------------------
@pytest.mark.parametrize("text, pair", [
    ("tol=1e-12", ("tol", 1e-12)), ('hessian="exact"', ("hessian", "exact")), ("hessian=exact", ("hessian", "exact")),
    ("phase_one=false", ("phase_one", False)), ('qp_solver="osqp"', ("qp_solver", "osqp")),
    ("max_iterations=3", ("max_iterations", 3)), ("x0=[1, 2, 0, 0]", ("x0", [1, 2, 0, 0])),
    ("slack=single-root", ("slack", "single-root")),
])
def test_option_values_are_toml_or_bare_words(text, pair):
    assert option_pair(text) == pair


def test_an_option_goes_to_every_selected_solver_that_has_it():
    defaults = {"a": {"tol": 1e-10, "max_iterations": 5}, "b": {"tol": 1.0, "hessian": "gn"}, "c": {"ftol": 1.0}}
    got = solver_options([("tol", 1), ("hessian", "exact")], defaults)
    assert got == {"a": {"tol": 1.0}, "b": {"tol": 1.0, "hessian": "exact"}}
    assert isinstance(got["a"]["tol"], float)


def test_solve_with_option_matches_the_api(capsys):
    code, out, err = run_cli(capsys, "solve", "fig6", "--frequency", "2", "--option", "max_iterations=2",
                             "--option", "rtol=1e-6", "--json")
    assert code == 0, err
    case = ctma.load_scenario("fig6").realize(2.0, ctma.load_scenario("fig6").perturbation["amplitude"],
                                              seed=np.random.SeedSequence([0, 0]))
    for row in json.loads(out):
        res = ctma.solve(case.modes[row["mode"]], "gauss-newton", max_iterations=2, rtol=1e-6)
        assert row["iterations"] == res.iterations <= 2 and row["status"] == res.status.name
        assert [row["x_rx"], row["x_ry"], row["x_vx"], row["x_vy"]] == pytest.approx(res.x, rel=1e-12, abs=0)


def test_sweep_passes_options_only_to_the_solvers_that_have_them(tmp_path, capsys):
    if "scipy-slsqp" not in ctma.available_solvers():
        pytest.skip("scipy-slsqp not available")
    scn = scenario_file(tmp_path / "tiny.toml", TINY_GRID)
    out = tmp_path / "t.parquet"
    code, _, err = run_cli(capsys, "compare", scn, "--solver", "gauss-newton,scipy-slsqp", "--option", "ftol=1e-10",
                           "--option", "max_iterations=3", "--out", out, "--workers", "1", "--quiet")
    assert code == 0, err
    assert storage.read_provenance(out)["options"] == {"gauss-newton": {"max_iterations": 3},
                                                       "scipy-slsqp": {"ftol": 1e-10, "max_iterations": 3}}
    assert (storage.read_table(out)["iterations"] <= 3).all()


# -- scenarios, --version --------------------------------------------------------------------
def test_scenarios_lists_every_builtin_with_its_title(capsys):
    code, out, _ = run_cli(capsys, "scenarios")
    assert code == 0
    rows = {line.split()[0]: line.split(None, 1)[1] for line in out.splitlines()[2:]}
    assert list(rows) == builtin_scenarios()
    assert rows["fig6"] == ctma.load_scenario("fig6").title


def test_version(capsys):
    code, out, _ = run_cli(capsys, "--version")
    assert code == 0 and out.strip() == f"ctma {ctma.__version__}"


# -- a closed pipe, SIGTERM --------------------------------------------------------------------
@pytest.mark.parametrize("argv", [["scenarios"], ["compare", "TINY", "--solver", "gauss-newton", "--workers", "1"]])
def test_closed_stdout_ends_quietly_with_141(tmp_path, argv):
    """As ``ctma compare fig6 | head -1``: the reader is gone before ctma writes."""
    argv = [str(scenario_file(tmp_path / "tiny.toml", TINY_GRID)) if a == "TINY" else a for a in argv]
    proc = ctma_process(*argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    proc.stdout.close()
    err = proc.stderr.read()
    proc.wait(timeout=120)
    proc.stderr.close()
    assert proc.returncode == 128 + signal.SIGPIPE and err == ""


def test_sigterm_during_a_sweep_ends_quietly_with_143_and_keeps_the_rows(tmp_path):
    lines = {'frequency = { start = 0.1, stop = 10.0, num = 61, spacing = "log" }':
             'frequency = { start = 0.1, stop = 10.0, num = 400, spacing = "log" }', "samples = 100": "samples = 30"}
    scn = scenario_file(tmp_path / "long.toml", lines)
    out = tmp_path / "t.parquet"
    parts = tmp_path / "t.parquet.parts"
    proc = ctma_process("sweep", scn, "--out", out, "--workers", "2", "--batch-size", "1", "--quiet",
                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=tmp_path, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not list(parts.glob("part-*.parquet")):
            assert proc.poll() is None and time.monotonic() < deadline, "no rows were written"
            time.sleep(0.005)
        seen = len(list(parts.glob("part-*.parquet")))
        os.kill(proc.pid, signal.SIGTERM)
        err = proc.stderr.read()
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        proc.stderr.close()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert err.splitlines() == ["ctma: terminated; the rows of finished batches are saved: rerun the same "
                                "command to resume"], err
    kept = storage.read_table(parts)
    assert seen <= len(list(parts.glob("part-*.parquet"))) < 400 and len(kept) >= 3 * seen
    assert not kept.duplicated(list(storage.KEY)).any() and not out.exists()
