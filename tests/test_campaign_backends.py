"""Campaigns on real backends: the shipped smoke campaign on a local pool and on a Dask LocalCluster gives identical
rows; a campaign interrupted (Ctrl-C) and killed (SIGKILL) resumes with every case exactly once; a worker killed
mid-campaign, local or Dask, costs only its case."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from conftest import REPO, SMOKE_SPEC, wait_for

from fcsim.campaign import DaskCluster, LocalPool, expand, load_spec, parse_spec, read_rows, run_campaign
from fcsim.campaign.store import JOURNAL

SMALL = """
[campaign]
name = "small"
scenario = "hover"
duration_s = 12.0
seed = 5
hold_s = 4.0

[axes]
rotors = ["4", "2,4", "none"]
detection = ["detected", "announced"]
"""  # LQI only: an MPC case costs three times the CPU, and these tests are about the backends, not the controllers


def without_wall(rows: list[dict]) -> dict[str, dict]:
    return {r["case_id"]: {k: v for k, v in r.items() if k != "wall_s"} for r in rows}


def same(a: dict, b: dict) -> bool:
    """Rows equal, NaN equal to NaN."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def journal_rows(out: Path) -> int:
    try:
        return (out / JOURNAL).read_bytes().count(b"\n")
    except OSError:
        return 0


def campaign_command(spec: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "fcsim.cli", "campaign", str(spec), "--out", str(out), *extra]


def processes_writing(out: Path) -> list[int]:
    """Processes whose command line names `out` (a campaign and its forked workers)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if str(out).encode() in (entry / "cmdline").read_bytes():
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


@pytest.fixture(scope="module")
def dask_cluster():
    """A real Dask LocalCluster of two single-threaded worker processes, on loopback."""
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      host="127.0.0.1") as cluster, Client(cluster) as client:
        yield cluster, client


def test_smoke_gives_identical_rows_on_a_local_pool_and_on_a_dask_cluster(tmp_path: Path, dask_cluster) -> None:
    """Acceptance: `fcsim campaign` on the smoke spec writes its files; the same cases on Dask give the same rows
    (all columns but wall_s), so a campaign flown twice gives identical outcomes for every case (0 flaky). The
    suite flies the smoke spec's axes and seed with 16 samples instead of 48 (its time budget); all 48 on both
    backends: README.md, "Where it survives"."""
    spec = tmp_path / "smoke16.toml"
    spec.write_text(SMOKE_SPEC.read_text().replace("samples = 48", "samples = 16"))
    cases = expand(load_spec(spec))
    assert len(cases) == 16
    local = tmp_path / "local"
    proc = subprocess.run(campaign_command(spec, local, "--workers", "2", "--json"), capture_output=True, text=True,
                          timeout=600, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout)
    assert summary["cases"] == 16
    for name in ("spec.toml", "results.parquet", "summary.json", "outcomes.png", "detect_latency.png",
                 "deviation.png", "survival_speed_m_s_rotors.png", "survival_controller_detection.png"):
        assert (local / name).stat().st_size > 0, name
    assert (local / "spec.toml").read_text() == spec.read_text()

    cluster, _ = dask_cluster
    rows: list[dict] = []
    DaskCluster(address=cluster.scheduler_address).run(cases, rows.append)
    on_pool, on_dask = without_wall(read_rows(local)), without_wall(rows)
    assert sorted(on_pool) == sorted(on_dask) == sorted(case.case_id for case in cases)
    differing = [case for case in on_dask if not same(on_pool[case], on_dask[case])]
    assert not differing, (differing[:3], on_pool[differing[0]], on_dask[differing[0]])
    print(f"\nsmoke (16 samples): {summary['survived']}/16 survived; all 16 identical on Dask")


def test_interrupted_and_killed_campaigns_resume_with_every_case_once(tmp_path: Path) -> None:
    spec = tmp_path / "small.toml"
    spec.write_text(SMALL)
    out = tmp_path / "out"
    total = len(expand(parse_spec(SMALL)))

    # Ctrl-C: status 130, the rows done are kept, and the message says how to resume.
    proc = subprocess.Popen(campaign_command(spec, out, "--workers", "1"), cwd=REPO, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    wait_for(lambda: journal_rows(out) >= 1, 120, 0.05, what="a first row")
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert f"fcsim campaign {spec} --out {out} --resume" in err
    kept = len(read_rows(out))
    assert 1 <= kept < total

    # Without --resume the directory is refused, nothing flown.
    refused = subprocess.run(campaign_command(spec, out), capture_output=True, text=True, timeout=60, cwd=REPO)
    assert refused.returncode == 2 and "holds results already: --resume" in refused.stderr

    # SIGKILL of the campaign alone: its workers die with it; the rows written stay.
    proc = subprocess.Popen(campaign_command(spec, out, "--workers", "2", "--resume"), cwd=REPO,
                            stderr=subprocess.DEVNULL)
    wait_for(lambda: len(read_rows(out)) >= kept + 2, 120, 0.05, what="two more rows")
    proc.kill()
    proc.wait(timeout=30)
    wait_for(lambda: not processes_writing(out), 30, 0.05, what="the killed campaign's workers to die with it")
    stored = len(read_rows(out))
    assert kept + 2 <= stored <= total

    done = subprocess.run(campaign_command(spec, out, "--workers", "2", "--resume", "--json"), capture_output=True,
                          text=True, timeout=300, cwd=REPO)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = read_rows(out)
    ids = [r["case_id"] for r in rows]
    assert len(ids) == len(set(ids)) == total and set(ids) == {c.case_id for c in expand(parse_spec(SMALL))}
    assert json.loads(done.stdout)["cases"] == total
    assert (out / JOURNAL).stat().st_size == 0
    import pyarrow.parquet as pq

    assert pq.read_table(out / "results.parquet").num_rows == total


def _kill_one_worker_after_a_row(out: Path, pids, errors: list) -> threading.Thread:
    def kill() -> None:
        try:
            wait_for(lambda: journal_rows(out) >= 1, 120, 0.05, what="a first row")
            victims = pids()
            assert victims, "no worker process found"
            os.kill(victims[0], signal.SIGKILL)
        except BaseException as exc:  # reported by the test
            errors.append(exc)

    thread = threading.Thread(target=kill, daemon=True)
    thread.start()
    return thread


def _children() -> list[int]:
    me = os.getpid()
    return [int(p) for p in Path(f"/proc/{me}/task/{me}/children").read_text().split()]


def test_a_local_worker_killed_mid_campaign_costs_only_its_case(tmp_path: Path) -> None:
    out = tmp_path / "local"
    spec = parse_spec(SMALL)
    before = set(_children())
    errors: list = []
    killer = _kill_one_worker_after_a_row(out, lambda: sorted(set(_children()) - before), errors)
    outcome = run_campaign(spec, out, LocalPool(2), plots=False, show_progress=False)
    killer.join(timeout=5)
    assert not errors, errors
    rows = read_rows(out)
    assert len({r["case_id"] for r in rows}) == len(rows) == len(expand(spec)) == outcome.summary["cases"]
    assert all(r["outcome"] != "ERROR" for r in rows), [r["error"] for r in rows if r["outcome"] == "ERROR"]


def test_a_dask_worker_killed_mid_campaign_does_not_stop_it(tmp_path: Path, dask_cluster) -> None:
    cluster, client = dask_cluster
    out = tmp_path / "dask"
    spec = parse_spec(SMALL)
    errors: list = []
    killer = _kill_one_worker_after_a_row(out, lambda: sorted(client.run(os.getpid).values()), errors)
    run_campaign(spec, out, DaskCluster(address=cluster.scheduler_address), plots=False, show_progress=False)
    killer.join(timeout=5)
    assert not errors, errors
    rows = read_rows(out)
    assert len({r["case_id"] for r in rows}) == len(rows) == len(expand(spec))
    # The case in flight was rescheduled on a worker (the nanny restarts the killed one): flown, not lost.
    assert sum(r["outcome"] == "ERROR" for r in rows) == 0
