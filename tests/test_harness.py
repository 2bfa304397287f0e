"""The sweep engine: task expansion, shared realizations, executors, the resumable store, failures."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import constrained_tma as ctma
from constrained_tma.study import harness, storage
from constrained_tma.study.executors import DaskExecutor, ProcessExecutor, SerialExecutor, make_executor
from constrained_tma.solvers import get_solver
from constrained_tma.solvers.gauss_newton import batch as gauss_newton_batch
from constrained_tma.solvers.gauss_newton.solver import GaussNewton

FREQUENCIES = [0.5, 1.0, 2.0]


def loadable(name: str) -> bool:
    try:
        get_solver(name)
    except (ImportError, ValueError):
        return False
    return True


# The paper's estimator and one constrained baseline: enough to cross modes with two solvers.
SOLVERS = [name for name in ("gauss-newton", "scipy-slsqp") if loadable(name)]
needs_two = pytest.mark.skipif(len(SOLVERS) < 2, reason="scipy-slsqp is not loadable here")


def tiny(runs: int = 2, samples: int = 30, **sweep) -> ctma.Scenario:
    """Figure 8's Monte Carlo set-up (noise, random phase, two constraint settings) on a tiny grid."""
    data = ctma.load_scenario("fig8").to_dict()
    data["sampling"]["samples"] = samples
    data["sweep"].update(frequency=FREQUENCIES, runs=runs, **sweep)
    return ctma.Scenario.from_dict(data, source="<tiny fig8>")


def without_time(table: pd.DataFrame) -> pd.DataFrame:
    """The table by key, without the one column that depends on the machine's load."""
    return table.drop(columns="solve_time").sort_values(list(storage.KEY)).reset_index(drop=True)


# -- expansion and realizations -------------------------------------------------------------
def test_one_row_per_task_with_every_key_once():
    scn = tiny(runs=2, amplitude=[1e-3, -1e-3])
    table = harness.sweep(scn, SOLVERS)
    expected = len(FREQUENCIES) * 2 * 2 * len(scn.mode_names) * len(SOLVERS)
    assert len(table) == expected
    assert not table.duplicated(list(storage.KEY)).any()
    assert set(table["mode"]) == {"unconstrained", "equality", "inequality"}
    assert list(table.columns[:len(storage.COLUMNS)]) == list(storage.COLUMNS)


def test_rows_come_from_seedsequence_of_seed_and_run():
    """Each row is the public API's solve of ``realize(f, a, SeedSequence([seed, run]))``."""
    scn = tiny(runs=2, seed=7)
    table = harness.sweep(scn, ["gauss-newton"])
    for row in table.itertuples():
        case = scn.realize(row.frequency, row.amplitude, seed=np.random.SeedSequence([7, row.run]))
        res = ctma.solve(case.modes[row.mode], "gauss-newton")
        np.testing.assert_array_equal([row.x_rx, row.x_ry, row.x_vx, row.x_vy], res.x)
        np.testing.assert_array_equal([row.true_rx, row.true_ry, row.true_vx, row.true_vy], case.truth)
        assert row.phase_deg == case.phase_deg and row.seed == 7
        assert row.iterations == res.iterations and row.status == res.status.name
        err = ctma.errors(res.x, case.truth, case.problem)
        assert row.err_range == err["range"] and row.err_speed == err["speed"]


@needs_two
def test_modes_and_solvers_of_a_run_share_one_realization():
    table = harness.sweep(tiny(runs=3), SOLVERS)
    per_point = table.groupby(["frequency", "amplitude", "run"])
    assert (per_point["phase_deg"].nunique() == 1).all()
    # Runs differ in phase (random_phase) ...
    assert table.groupby("run")["phase_deg"].first().nunique() == 3
    # ... and one run shares its phase across frequencies (the seed is keyed by run only).
    assert (table.groupby("run")["phase_deg"].nunique() == 1).all()
    bounded = table[table["mode"] == "equality"]
    np.testing.assert_allclose(bounded["speed_min"], 0.01)
    np.testing.assert_allclose(bounded["speed_max"], 0.01)
    assert table.loc[table["mode"] == "unconstrained", "speed_min"].isna().all()


def test_solver_that_refuses_bounds_gets_no_constrained_tasks():
    if not loadable("scipy-lsq"):
        pytest.skip("scipy-lsq is not loadable here")
    scn = tiny(runs=1)
    refused = harness.unsupported(scn, ["gauss-newton", "scipy-lsq"])
    assert set(refused) == {("scipy-lsq", "equality"), ("scipy-lsq", "inequality")}
    table = harness.sweep(scn, ["gauss-newton", "scipy-lsq"])
    assert set(table.loc[table["solver"] == "scipy-lsq", "mode"]) == {"unconstrained"}
    assert len(table) == len(FREQUENCIES) * (3 + 1)


def test_unknown_solver_and_option_are_refused_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="unknown solver 'nope'"):
        harness.sweep(tiny(), ["nope"], out=tmp_path / "t.parquet")
    with pytest.raises(ValueError, match="no option 'bogus'"):
        harness.sweep(tiny(), ["gauss-newton"], options={"gauss-newton": {"bogus": 1}})
    assert not (tmp_path / "t.parquet.parts").exists()


# -- executors ------------------------------------------------------------------------------
@needs_two
def test_serial_pool_and_dask_give_identical_tables():
    pytest.importorskip("distributed", reason="the Dask executor needs the [dask] extra: pip install 'constrained-tma[dask]'")
    scn = tiny(runs=2)
    serial = harness.sweep(scn, SOLVERS, executor=SerialExecutor())
    with ProcessExecutor(2) as pool:
        # Batches of one realization and of the default size: batching must not reach the rows.
        pooled = harness.sweep(scn, SOLVERS, executor=pool, batch=1)
        pooled_again = harness.sweep(scn, SOLVERS, executor=pool)  # the same workers, reused
    with DaskExecutor("local", workers=2, processes=False) as dask:
        distributed = harness.sweep(scn, SOLVERS, executor=dask, batch=2)
    expected = without_time(serial)
    for table in (pooled, pooled_again, distributed):
        pd.testing.assert_frame_equal(without_time(table), expected, check_exact=True)


def _blas_threads(_):
    from threadpoolctl import threadpool_info
    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


@needs_two
def test_pool_processes_run_their_blas_on_one_thread():
    """The parallelism is the processes' (constrained_tma.study.executors): each worker's BLAS
    is held to one thread, so that its spinning threads do not take the other workers' cores."""
    with ProcessExecutor(2) as pool:
        counts = list(pool.map_unordered(_blas_threads, range(4)))
    assert all(counts) and all(n == 1 for threads in counts for n in threads), counts


def test_unreachable_dask_scheduler_is_a_clear_error(closed_port):
    pytest.importorskip("distributed", reason="the Dask executor needs the [dask] extra: pip install 'constrained-tma[dask]'")
    from constrained_tma.study.executors import ExecutorError

    with pytest.raises(ExecutorError, match="cannot reach the Dask scheduler"):
        make_executor(dask=f"tcp://127.0.0.1:{closed_port}", timeout=0.5)


def test_one_worker_runs_in_process():
    assert isinstance(make_executor(workers=1), SerialExecutor)
    with pytest.raises(ValueError, match="positive integer"):
        make_executor(workers=0)


# -- the store ------------------------------------------------------------------------------
def test_rerun_skips_finished_tasks_and_adds_a_new_solver(tmp_path):
    out = tmp_path / "fig8.parquet"
    scn = tiny(runs=1)
    first = harness.sweep(scn, ["gauss-newton"], out=out, batch=1)
    assert not (tmp_path / "fig8.parquet.parts").exists()  # finished: the table holds the rows and provenance
    again = harness.sweep(scn, ["gauss-newton"], out=out)
    pd.testing.assert_frame_equal(again, first, check_exact=True)  # solve_time too: nothing re-solved
    pd.testing.assert_frame_equal(storage.read_table(out), first, check_exact=True)
    if len(SOLVERS) > 1:
        both = harness.sweep(scn, SOLVERS, out=out)
        assert set(both["solver"]) == set(SOLVERS)
        pd.testing.assert_frame_equal(both[both["solver"] == "gauss-newton"].reset_index(drop=True), first,
                                      check_exact=True)
        assert len(storage.read_table(out)) == len(both)


def test_changed_scenario_under_the_same_output_is_refused(tmp_path):
    out = tmp_path / "t.parquet"
    harness.sweep(tiny(samples=30), ["gauss-newton"], out=out)
    with pytest.raises(storage.StoreError, match=r"different set-up \(scenario\.sampling\.samples: 30 -> 31\)"):
        harness.sweep(tiny(samples=31), ["gauss-newton"], out=out)
    with pytest.raises(storage.StoreError, match="options"):
        harness.sweep(tiny(samples=30), ["gauss-newton"], out=out, options={"gauss-newton": {"max_iterations": 9}})


def test_csv_table_round_trips_every_float_bit(tmp_path):
    scn = tiny(runs=1)
    from_parquet = harness.sweep(scn, ["gauss-newton"], out=tmp_path / "t.parquet")
    harness.sweep(scn, ["gauss-newton"], out=tmp_path / "t.csv")
    pd.testing.assert_frame_equal(without_time(storage.read_table(tmp_path / "t.csv")),
                                  without_time(from_parquet), check_exact=True)


def test_leftover_temporary_part_is_ignored_and_removed(tmp_path, monkeypatch):
    out = tmp_path / "t.parquet"
    scn = tiny(runs=1)
    with monkeypatch.context() as m, pytest.raises(KeyboardInterrupt):  # stopped before the table: parts stay
        m.setattr(storage.TableStore, "write_table", lambda self, frame: (_ for _ in ()).throw(KeyboardInterrupt))
        harness.sweep(scn, ["gauss-newton"], out=out, batch=1)
    parts_dir = tmp_path / "t.parquet.parts"
    first = sorted(parts_dir.glob("part-*.parquet"))[0]
    first.unlink()  # as if killed before this part was renamed into place ...
    (parts_dir / "part-00000000000000000001-1.parquet.1.tmp").write_bytes(b"half a file")  # ... mid-write
    table = harness.sweep(scn, ["gauss-newton"], out=out)
    assert len(table) == len(FREQUENCIES) * 3 and not table.duplicated(list(storage.KEY)).any()
    assert not parts_dir.exists()  # the .tmp with it


def test_a_second_writer_is_refused(tmp_path):
    pytest.importorskip("fcntl")
    store = storage.TableStore(tmp_path / "t.parquet", {"scenario": {}})
    with store, pytest.raises(storage.StoreError, match="another sweep"):
        with storage.TableStore(tmp_path / "t.parquet", {"scenario": {}}):
            pass


def test_output_needs_a_table_suffix(tmp_path):
    with pytest.raises(storage.StoreError, match=r"\.parquet or \.csv"):
        harness.sweep(tiny(), ["gauss-newton"], out=tmp_path / "t.txt")


# -- failures -------------------------------------------------------------------------------
def test_solver_raising_inside_run_gives_failed_rows_and_the_sweep_completes(monkeypatch):
    """The loop raising for the bounded stack: solve_batch solves those problems one at a time,
    where the solver raises too: failed rows, the sweep goes on."""
    original = GaussNewton.run
    original_batch = gauss_newton_batch.run

    def run(self, problem, x0, options):
        if problem.is_bounded:
            raise RuntimeError("boom in the bounded solve")
        return original(self, problem, x0, options)

    def run_batch(problems, x0, options):
        if problems[0].is_bounded:
            raise RuntimeError("boom in the bounded stack")
        return original_batch(problems, x0, options)

    monkeypatch.setattr(GaussNewton, "run", run)
    monkeypatch.setattr(gauss_newton_batch, "run", run_batch)
    table = harness.sweep(tiny(runs=1), ["gauss-newton"])
    bounded = table[table["mode"] != "unconstrained"]
    assert len(table) == len(FREQUENCIES) * 3
    assert not bounded["success"].any() and (bounded["status"] == "SOLVER_ERROR").all()
    assert bounded["message"].str.contains("RuntimeError: boom in the bounded solve").all()
    assert table.loc[table["mode"] == "unconstrained", "success"].all()


@pytest.mark.parametrize("solver", ["gauss-newton", "sqp-box"])
def test_a_programming_error_stops_the_sweep_and_keeps_the_finished_batches(tmp_path, monkeypatch, solver):
    """A TypeError out of ``solve`` (sqp-box: one task at a time) or out of ``solve_batch``
    (gauss-newton) is a bug, not a failed task: the sweep stops on it, the batches finished
    before it stay in the store, and the rerun (bug fixed) solves only what is left."""
    real_solve, real_batch = harness.solve, harness.solve_batch
    bad_frequency = FREQUENCIES[-1]

    def hit(problem):
        return problem.speed_bounds == (0.0, 0.03) and bad[0] == bad_frequency   # the last batch only

    def solve(problem, solver, **options):
        if hit(problem):
            raise TypeError("a bug in the inequality solve")
        return real_solve(problem, solver, **options)

    def solve_batch(problems, solver, **options):
        if any(hit(p) for p in problems):
            raise TypeError("a bug in the batch")
        return real_batch(problems, solver, **options)

    real_realize = ctma.Scenario.realize
    bad = [None]

    def realize(self, frequency=None, *args, **kwargs):
        bad[0] = frequency
        return real_realize(self, frequency, *args, **kwargs)

    monkeypatch.setattr(ctma.Scenario, "realize", realize)
    monkeypatch.setattr(harness, "solve", solve)
    monkeypatch.setattr(harness, "solve_batch", solve_batch)
    out = tmp_path / "t.parquet"
    with pytest.raises(TypeError, match="a bug in the"):
        harness.sweep(tiny(runs=1), [solver], out=out, batch=1)
    parts = sorted((tmp_path / "t.parquet.parts").glob("part-*.parquet"))
    assert len(parts) == len(FREQUENCIES) - 1        # every batch before the bad one is kept
    monkeypatch.setattr(harness, "solve", real_solve)
    monkeypatch.setattr(harness, "solve_batch", real_batch)
    table = harness.sweep(tiny(runs=1), [solver], out=out, batch=1)
    assert len(table) == len(FREQUENCIES) * 3 and table["success"].all()


def test_batched_tasks_give_the_rows_of_one_task_at_a_time(monkeypatch):
    """gauss-newton through solve_batch (the default) against the same sweep with the batch
    turned off (every task by solve): equal tables but for solve_time."""
    scenario = tiny(runs=2)
    batched = harness.sweep(scenario, ["gauss-newton", "sqp-box"])
    monkeypatch.setattr(harness, "BATCHED", ())
    single = harness.sweep(scenario, ["gauss-newton", "sqp-box"])
    columns = [c for c in batched.columns if c != "solve_time"]
    pd.testing.assert_frame_equal(batched[columns], single[columns])
    assert (batched["solver"] == "gauss-newton").sum() == len(FREQUENCIES) * 3 * 2


# -- helpers --------------------------------------------------------------------------------
def test_coarsen_keeps_the_range_and_limits_runs():
    coarse = harness.coarsen(ctma.load_scenario("fig8"), frequencies=9, runs=5)
    assert len(coarse.frequencies) == 9 and coarse.sweep["runs"] == 5
    assert coarse.frequencies[0] == pytest.approx(0.1) and coarse.frequencies[-1] == pytest.approx(10.0)
    assert np.allclose(np.diff(np.log(coarse.frequencies)), np.log(100.0) / 8)


def test_coarsen_keeps_the_extreme_noise_levels():
    coarse = harness.coarsen(ctma.load_scenario("crlb"), frequencies=9, runs=5, noise_levels=3)
    assert coarse.delay_stds == (1e-7, 1e-5, 2e-4) and coarse.sweep["runs"] == 5
    assert harness.coarsen(ctma.load_scenario("fig8")).delay_stds == (5e-5,)
    assert "delay_std_s" not in harness.coarsen(ctma.load_scenario("fig8")).to_dict()["sweep"]


# -- the noise axis -------------------------------------------------------------------------
LEVELS = [1e-6, 5e-5]


def tiny_crlb() -> ctma.Scenario:
    data = ctma.load_scenario("crlb").to_dict()
    data["sampling"]["samples"] = 30
    data["sweep"].update(runs=2, delay_std_s=LEVELS)
    return ctma.Scenario.from_dict(data, source="<tiny crlb>")


def test_crlb_sweeps_every_noise_level_and_resumes(tmp_path):
    scn = tiny_crlb()
    out = tmp_path / "crlb.parquet"
    table = harness.sweep(scn, ["gauss-newton"], out=out, batch=1)
    assert len(table) == len(LEVELS) * 2 * 3 and not table.duplicated(list(storage.KEY)).any()
    assert "delay_std_s" in storage.KEY
    assert sorted(table["delay_std_s"].unique()) == LEVELS
    for row in table.itertuples():
        case = scn.realize(row.frequency, row.amplitude, seed=np.random.SeedSequence([0, row.run]),
                           delay_std_s=row.delay_std_s)
        assert case.modes[row.mode].sigma == row.delay_std_s
        res = ctma.solve(case.modes[row.mode], "gauss-newton")
        np.testing.assert_array_equal([row.x_rx, row.x_ry, row.x_vx, row.x_vy], res.x)
    again = harness.sweep(scn, ["gauss-newton"], out=out)
    pd.testing.assert_frame_equal(again, table, check_exact=True)  # solve_time too: nothing re-solved


def test_store_written_before_the_noise_key_is_refused(tmp_path):
    out = tmp_path / "t.parquet"
    scn = tiny(runs=1)
    old = harness.provenance(scn, {})
    del old["key"]  # what a store of the six-column key recorded
    with storage.TableStore(out, old):
        pass
    with pytest.raises(storage.StoreError, match="different set-up .*key"):
        harness.sweep(scn, ["gauss-newton"], out=out)


def test_constraints_column_describes_each_modes_problem():
    """``constraints`` is the mode's Problem's constraints described; speed_min/speed_max the speed
    constraint's bounds in L/s (NaN without one); max_violation the Problem's own, recomputed."""
    data = tiny(runs=1).to_dict()
    data["constraint"].append({"label": "mix", "speed": [0.0, 2.0], "course_deg": [-10.0, 10.0],
                               "range": [0.5, float("inf")], "known_side": True})
    data["constraint"].append({"label": "side only", "known_side": True})
    scn = ctma.Scenario.from_dict(data, source="<mixed>")
    table = harness.sweep(scn, ["gauss-newton"])
    assert pd.api.types.is_string_dtype(table["constraints"])
    by_mode = table.groupby("mode")["constraints"].unique()
    # fig8's truth: 0.01 L/s on course 045 at 80 L; the settings are relative to it
    assert list(by_mode["unconstrained"]) == [""]
    assert list(by_mode["equality"]) == ["speed = 0.01 L/s"]
    assert list(by_mode["inequality"]) == ["speed in [0, 0.03] L/s"]
    assert list(by_mode["mix"]) == ["speed in [0, 0.02] L/s; course in [35, 55] deg; range_at(0) >= 40 L; "
                                    "known side: offset_at(0) >= 0 L"]
    assert list(by_mode["side only"]) == ["known side: offset_at(0) >= 0 L"]
    side = table[table["mode"] == "side only"]
    assert side["speed_min"].isna().all() and side["speed_max"].isna().all()
    mix = table[table["mode"] == "mix"]
    np.testing.assert_array_equal(mix["speed_min"], 0.0)
    np.testing.assert_allclose(mix["speed_max"], 0.02, rtol=1e-15)
    for row in mix.itertuples():
        case = scn.realize(row.frequency, row.amplitude, seed=np.random.SeedSequence([scn.sweep["seed"], row.run]))
        problem = case.modes["mix"]
        x = np.array([row.x_rx, row.x_ry, row.x_vx, row.x_vy])
        scales = np.array([0.02, 1.0, 40.0, 1.0])  # S_max, 1 deg, the range bound, the offset floor 1 L
        assert row.max_violation == pytest.approx(float(np.max(problem.violations(x) / scales)), abs=1e-15)


def test_store_with_general_settings_resumes(tmp_path):
    """The provenance of a setting with range = [lo, inf] round-trips (JSON Infinity), so a rerun resumes."""
    data = tiny(runs=1).to_dict()
    data["constraint"] = [{"label": "far", "range": [0.5, float("inf")], "bearing_deg": [-5.0, 5.0],
                           "reference_time_s": 6.0}]
    scn = ctma.Scenario.from_dict(data, source="<far>")
    out = tmp_path / "far.parquet"
    first = harness.sweep(scn, ["gauss-newton"], out=out)
    again = harness.sweep(ctma.Scenario.from_dict(scn.to_dict(), source="<far>"), ["gauss-newton"], out=out)
    pd.testing.assert_frame_equal(again, first, check_exact=True)  # solve_time too: nothing re-solved
    recorded = storage.read_provenance(out)["scenario"]
    assert ctma.Scenario.from_dict(recorded) == scn


def test_store_of_an_older_table_version_is_refused_and_its_table_still_reads(tmp_path):
    out = tmp_path / "t.parquet"
    scn = tiny(runs=1)
    old = harness.provenance(scn, {})
    del old["table"]  # what a store written before the constraints column recorded
    with storage.TableStore(out, old):
        pass
    with pytest.raises(storage.StoreError, match="sweep table version 1, this sweep writes version 2.*re-run"):
        harness.sweep(scn, ["gauss-newton"], out=out)
    # A version-1 table file: no constraints column; it is filled from the speed bounds.
    table = harness.sweep(scn, ["gauss-newton"]).drop(columns="constraints")
    table.to_csv(tmp_path / "old.csv", index=False)
    again = storage.read_table(tmp_path / "old.csv")
    expected = {"unconstrained": "", "equality": "speed = 0.01 L/s", "inequality": "speed in [0, 0.03] L/s"}
    assert [expected[m] for m in again["mode"]] == list(again["constraints"])


def test_time_shares_sum_to_one():
    table = pd.DataFrame({"solver": ["a", "b", "a"], "solve_time": [1.0, 2.0, 1.0]})
    shares = harness.time_shares(table)
    assert shares.loc["a", "share"] == pytest.approx(0.5) and shares["share"].sum() == pytest.approx(1.0)


@pytest.fixture
def closed_port() -> int:
    """A localhost TCP port nobody listens on (bound, then released)."""
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_the_turn_axis_is_part_of_the_task_key(tmp_path):
    data = ctma.load_scenario("maneuver").to_dict()
    data["sweep"]["turn_deg"] = [0.0, 1.0, -1.0]
    scn = ctma.Scenario.from_dict(data, source="<tiny maneuver>")
    out = tmp_path / "maneuver.parquet"
    table = harness.sweep(scn, ["gauss-newton"], out=out, progress=False)
    assert len(table) == 3 * len(scn.mode_names) and sorted(table["turn_deg"].unique()) == [-1.0, 0.0, 1.0]
    assert not table.duplicated(list(storage.KEY)).any()
    again = harness.sweep(scn, ["gauss-newton"], out=out, progress=False)  # resumed: nothing left to solve
    pd.testing.assert_frame_equal(again.drop(columns="solve_time"), table.drop(columns="solve_time"))
    for turn, rows in table.groupby("turn_deg"):  # each row solved on the scenario at its turn
        case = scn.at_turn(turn).realize()
        row = rows[rows["mode"] == "unconstrained"].iloc[0]
        expected = ctma.solve(case.modes["unconstrained"], "gauss-newton").x
        np.testing.assert_allclose(row[["x_rx", "x_ry", "x_vx", "x_vy"]].to_numpy(float), expected, rtol=1e-12)
    assert {key[6] for key in harness.task_keys(ctma.load_scenario("fig6"), ["gauss-newton"])} == {0.0}
