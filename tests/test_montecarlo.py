"""Monte Carlo on dask.distributed: seeds, aggregation, worker-count invariance, a real cluster."""

from __future__ import annotations

import contextlib
import io
import socket
import warnings
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from dask.distributed import Client

from aidnav.studies import montecarlo
from aidnav.studies.montecarlo import RESULT_FILE, aggregate, montecarlo_study, run_one, run_seeds
from aidnav.errors import ConfigError
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import run_scenario

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "cruise-fixes.toml"
SHORT = ["scenario.duration_s=60"]
RUNS = 3
DASK = Path(sys.executable).with_name("dask")


def _navigation_part(report: dict) -> dict:
    """What must not depend on the worker count: everything but timings, folders and cluster."""
    table = [{k: v for k, v in row.items() if k not in ("dir", "wall_s", "cpu_s", "worker", "worker_peak_mb", "worker_rss_mb")} for row in report["table"]]
    for row in table:
        row["figures"] = {est: {m: v for m, v in figs.items() if m != "wall_s"} for est, figs in row["figures"].items()}
    return {k: report[k] for k in ("base_seed", "runs_ok", "runs_failed", "statistics", "consistency")} | {"table": table}


@pytest.fixture(scope="module")
def local_reports(tmp_path_factory):
    """The study on local clusters of 1 and 2 workers; ``"stderr"``: what the first one printed
    there, with dask's default port 8787 taken (by another cluster, or here), and its warnings."""
    base = tmp_path_factory.mktemp("mc-local")
    err = io.StringIO()
    with contextlib.ExitStack() as stack:
        held = stack.enter_context(socket.socket())
        with contextlib.suppress(OSError):  # already taken: the condition wanted
            held.bind(("", 8787))
            held.listen()
        stack.enter_context(contextlib.redirect_stderr(err))
        caught = stack.enter_context(warnings.catch_warnings(record=True))
        warnings.simplefilter("always")
        reports = {1: montecarlo_study(load_scenario(SCENARIO, SHORT), RUNS, base / "w1", workers=1)}
    reports[2] = montecarlo_study(load_scenario(SCENARIO, SHORT), RUNS, base / "w2", workers=2)
    return reports | {"stderr": err.getvalue() + "".join(f"{w.category.__name__}: {w.message}\n" for w in caught)}


def test_run_seeds_are_spawned_children_of_the_base_seed():
    seeds = run_seeds(42, 5)
    children = np.random.SeedSequence(42).spawn(5)
    for s, child in zip(seeds, children):
        hi, lo = child.generate_state(2, np.uint32)
        assert s == ((int(hi) << 32) | int(lo)) >> 1
    assert run_seeds(42, 3) == seeds[:3]  # seed k does not depend on the run count
    assert len(set(seeds)) == 5 and all(0 <= s < 2**63 for s in seeds)
    assert run_seeds(43, 1) != seeds[:1]
    with pytest.raises(ConfigError, match="runs"):
        run_seeds(42, 0)
    with pytest.raises(ConfigError, match="base_seed"):
        run_seeds(-1, 2)


def test_same_seed_same_numbers_whatever_the_worker_count(local_reports):
    one, two = local_reports[1], local_reports[2]
    assert one["runs_ok"] == two["runs_ok"] == RUNS and one["failures"] == []
    assert _navigation_part(one) == _navigation_part(two)
    # and the runs are really different draws
    pos = [row["figures"]["ekf-normal-gravity"]["pos_rms_m"] for row in one["table"]]
    assert len(set(pos)) == RUNS
    assert one["statistics"]["ekf-normal-gravity"]["pos_rms_m"]["std"] > 0


def test_a_run_is_the_scenario_run_with_its_seed(local_reports, tmp_path):
    """Run 1 of the study equals ``run_scenario`` of the scenario with run 1's seed, in this process."""
    row = local_reports[1]["table"][1]
    assert row["seed"] == run_seeds(42, 2)[1]
    direct = run_scenario(load_scenario(SCENARIO, [*SHORT, f"scenario.seed={row['seed']}"]), tmp_path / "direct")
    for est, figs in direct["runs"].items():
        for metric in ("pos_rms_m", "hpos_max_m", "h_rms_m", "nees_mean", "nis_mean"):
            assert row["figures"][est][metric] == figs[metric]
    assert (Path(row["dir"]) / "summary.json").exists()


def test_written_file_and_consistency_bands(local_reports):
    report = local_reports[2]
    on_disk = json.loads((Path(report["table"][0]["dir"]).parents[1] / RESULT_FILE).read_text())
    assert on_disk["statistics"] == report["statistics"]
    for est in ("ekf-normal-gravity", "ekf-gradiometer"):
        nees = report["consistency"][est]["nees"]
        assert nees["dof"] == 9 and nees["n_runs"] == RUNS
        lo, hi = nees["band"]
        # chi2(27)/3 two-sided 95 %: 14.573/3 and 43.195/3 (tables)
        assert lo == pytest.approx(14.573 / 3, abs=2e-3) and hi == pytest.approx(43.195 / 3, abs=2e-3)
        nis = report["consistency"][est]["nis"]
        assert nis["dof_total"] > 0 and nis["band"][0] < 1.0 < nis["band"][1]
    assert set(report["timing"]["ekf-normal-gravity"]) == {"wall_s"}
    assert report["timing"]["run"]["cpu_s"]["min"] > 0 and report["timing"]["run"]["wall_s"]["n"] == RUNS
    assert "wall_s" not in report["statistics"]["ekf-normal-gravity"]


def test_stderr_is_quiet_off_a_terminal(local_reports):
    """Piped, the study prints neither its progress bar nor dask's warnings (port 8787 taken included)."""
    assert local_reports["stderr"] == ""


def test_aggregate_statistics_and_failures():
    def ok(run, x):
        return {"run": run, "seed": run, "dir": f"/r/{run}", "status": "ok", "error": None,
                "figures": {"ins": {"pos_rms_m": x, "wall_s": 0.1 * run, "measurements.fix": 2.0}}, "consistency": {}}  # fmt: skip

    failed = {"run": 1, "seed": 1, "dir": "/r/1", "status": "failed", "error": "DataError: boom", "figures": {}, "consistency": {}}
    agg = aggregate([ok(3, 4.0), failed, ok(0, 3.0), ok(2, 12.0)])
    s = agg["statistics"]["ins"]["pos_rms_m"]
    assert s["n"] == 3 and s["mean"] == pytest.approx(19 / 3) and s["median"] == 4.0
    assert s["min"] == 3.0 and s["max"] == 12.0
    assert s["std"] == pytest.approx(np.sqrt(((3 - 19 / 3) ** 2 + (4 - 19 / 3) ** 2 + (12 - 19 / 3) ** 2) / 2))
    assert s["rms"] == pytest.approx(np.sqrt((9 + 16 + 144) / 3))
    assert agg["statistics"]["ins"]["measurements.fix"]["std"] == 0.0
    assert agg["timing"]["ins"]["wall_s"]["max"] == pytest.approx(0.3)
    assert [r["run"] for r in agg["table"]] == [0, 1, 2, 3]
    assert agg["runs_ok"] == 3 and agg["runs_failed"] == 1
    assert agg["failures"] == [{"run": 1, "seed": 1, "error": "DataError: boom", "dir": "/r/1"}]
    one = aggregate([ok(0, 5.0)])["statistics"]["ins"]["pos_rms_m"]
    assert one["std"] is None and one["rms"] == 5.0


def test_a_failing_run_is_reported_not_raised(tmp_path):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("x")
    cfg = load_scenario(SCENARIO, SHORT)
    res = run_one(cfg, str(blocker), 0, 42)
    assert res["status"] == "failed" and res["error"].startswith("ConfigError: out_dir")


def test_a_failed_run_is_reported_in_the_study(tmp_path):
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "0001").write_text("a file where run 1 wants its folder")
    report = montecarlo_study(load_scenario(SCENARIO, SHORT), 2, tmp_path, workers=1)
    assert report["runs_ok"] == 1 and report["runs_failed"] == 1
    (failure,) = report["failures"]
    assert failure["run"] == 1 and failure["seed"] == run_seeds(42, 2)[1] and failure["error"].startswith("ConfigError: out_dir")
    assert report["statistics"]["ekf-normal-gravity"]["pos_rms_m"]["n"] == 1
    assert json.loads((tmp_path / RESULT_FILE).read_text())["failures"] == report["failures"]


def test_unreachable_scheduler_is_a_config_error(tmp_path, monkeypatch):
    monkeypatch.setattr(montecarlo, "CONNECT_TIMEOUT_S", 2)
    with pytest.raises(ConfigError, match="scheduler: expected the address of a running dask scheduler"):
        montecarlo_study(load_scenario(SCENARIO, SHORT), 1, tmp_path, scheduler="tcp://127.0.0.1:9")


def test_bad_arguments_fail_before_any_cluster(tmp_path):
    with pytest.raises(ConfigError, match="runs"):
        montecarlo_study(load_scenario(SCENARIO, SHORT), 0, tmp_path)
    with pytest.raises(ConfigError, match="workers"):
        montecarlo_study(load_scenario(SCENARIO, SHORT), 2, tmp_path, workers=0)


@pytest.fixture
def dask_cluster(tmp_path):
    """A real ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1."""
    sched_file = tmp_path / "scheduler.json"
    procs: list[subprocess.Popen] = []
    logs = []
    shut_down = False

    def start(args, name):
        log = (tmp_path / f"{name}.log").open("w")
        logs.append(log)
        procs.append(subprocess.Popen([str(DASK), *args], cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT))

    def scheduler_address() -> str:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            assert procs[0].poll() is None, (tmp_path / "scheduler.log").read_text()
            try:
                return json.loads(sched_file.read_text())["address"]
            except (FileNotFoundError, json.JSONDecodeError, KeyError):
                time.sleep(0.2)
        raise AssertionError((tmp_path / "scheduler.log").read_text())

    try:
        start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)], "scheduler")
        address = scheduler_address()
        for i in range(2):
            start(["worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--nworkers", "1", "--no-dashboard"], f"worker{i}")
        with Client(address) as client:
            client.wait_for_workers(2, timeout=60)
        yield address
        with Client(address) as client:
            client.shutdown()  # scheduler and workers exit cleanly; terminate() below is the fallback
        shut_down = True
    finally:
        for p in reversed(procs):
            try:
                p.wait(timeout=15 if shut_down else 0.1)
            except subprocess.TimeoutExpired:
                p.terminate()
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        for log in logs:
            log.close()


def test_runs_through_a_real_scheduler_with_two_workers(dask_cluster, local_reports, tmp_path):
    report = montecarlo_study(load_scenario(SCENARIO, SHORT), RUNS, tmp_path / "remote", scheduler=dask_cluster)
    assert report["cluster"]["scheduler"] == dask_cluster and report["cluster"]["workers"] == 2
    assert _navigation_part(report) == _navigation_part(local_reports[1])
    assert all((tmp_path / "remote" / "runs" / f"{k:04d}" / "summary.json").exists() for k in range(RUNS))
