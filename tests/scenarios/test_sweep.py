"""``dobdrive sweep``: grid and Monte Carlo, worker-count and backend independence, resume, crashes, bad input."""

import hashlib
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from conftest import dobdrive_command
from conftest import run_dobdrive as dobdrive

from dobdrive.agent.errors import ScenarioError
from dobdrive.scenarios.sweep import Axis, Range, SweepSpec, max_workers, read_results

REPO = Path(__file__).resolve().parents[2]
MY_PD = f"{REPO / 'scenarios' / 'examples' / 'my_pd.py'}:MyPD"

GRID_9X9 = ["--grid", "speed_kmh=50:90:9", "mass_kg=1600:3200:9"]


def comparable(rows):
    """Rows without their timing and path (everything else must be identical)."""
    return sorted(({k: v for k, v in r.items() if k not in ("wall_s", "path")} for r in rows),
                  key=lambda r: (r["case_id"], r["controller"]))


def test_axes_ranges_and_monte_carlo_cases_are_reproducible():
    axis = Axis.parse("speed_kmh=50:90:9")
    assert axis.values()[0] == 50 and axis.values()[-1] == 90 and len(axis.values()) == 9
    assert Axis.parse("mass=2000").values() == [2000.0]
    spec = SweepSpec(ranges=(Range.parse("speed_kmh=50:90"), Range.parse("delay_s=0:0.3")), samples=20, seed=7)
    cases = spec.cases()
    assert cases == SweepSpec(ranges=spec.ranges, samples=20, seed=7).cases()
    assert cases != SweepSpec(ranges=spec.ranges, samples=20, seed=8).cases()
    assert all(50 <= c["speed_kmh"] <= 90 for c in cases)
    # delays are whole samples
    assert all(abs(c["actuator_delay_s"] / 0.01 - round(c["actuator_delay_s"] / 0.01)) < 1e-9 for c in cases)
    for text, message in [("speed_kmh=90:50:3", "min must be <= max"), ("speed_kmh=50:90:0", "at least 1 point"),
                          ("speed_kmh=50:90", "expected speed_kmh=MIN:MAX:N"), ("warp=1:2:3", "unknown parameter"),
                          ("speed_kmh=a:90:3", "must be a number"), ("speed_kmh", "expected NAME=MIN:MAX:N")]:
        with pytest.raises(ScenarioError, match=message):
            Axis.parse(text)


def test_grid_9x9_dob_against_pd_and_the_heat_map(tmp_path):
    """The issue's check: PD+DOB <= 0.55 PD at every grid point where PD is stable."""
    out, plot = tmp_path / "grid.parquet", tmp_path / "grid.png"
    done = dobdrive("sweep", *GRID_9X9, "--controller", "pd", "pd+dob", "--out", str(out), "--plot", str(plot),
                    "--workers", "2", "--json", "--no-progress", check=True)
    summary = json.loads(done.stdout)
    rows = read_results(out)
    assert len(rows) == 162 == summary["rows"]
    pd = {r["case_id"]: r for r in rows if r["controller"] == "pd"}
    dob = {r["case_id"]: r for r in rows if r["controller"] == "pd+dob"}
    checked = 0
    for cid, row in pd.items():
        assert {"speed_kmh", "mass_kg", "rms_lateral_m", "max_lateral_m", "stable", "wall_s"} <= set(row)
        if row["stable"]:
            checked += 1
            assert dob[cid]["stable"] and dob[cid]["rms_lateral_m"] <= 0.55 * row["rms_lateral_m"]
    assert checked == 81
    assert summary["dob_ratio"]["exceptions"] == [] and summary["dob_ratio"]["max_ratio"] <= 0.55
    worst = summary["worst"]["pd"]
    assert (worst["speed_kmh"], worst["mass_kg"]) == (90, 3200)  # the paper's worst corner d
    assert all(r["wall_s"] > 0 for r in rows)  # each run's time is recorded (speed itself: `dobdrive bench --sweep`)
    assert plot.read_bytes()[:4] == b"\x89PNG"
    text = dobdrive("sweep", "--grid", "speed_kmh=50:90:3", "--workers", "1", "--no-progress", check=True).stdout
    assert "worst RMS" in text and "PD+DOB / PD" in text


def test_same_results_whatever_the_workers_and_monte_carlo_seed(tmp_path):
    args = ["--samples", "12", "--seed", "3", "--ranges", "speed_kmh=50:90", "mass_kg=1600:3200", "wind_n=0:800",
            "--scenario", "paper-crosswind", "--no-progress", "--json"]
    one = json.loads(dobdrive("sweep", *args, "--workers", "1", check=True).stdout)["results"]
    two = json.loads(dobdrive("sweep", *args, "--workers", "2", check=True).stdout)["results"]
    assert len(one) == 24 and comparable(one) == comparable(two)
    other = json.loads(dobdrive("sweep", *args[:3], "4", *args[4:], "--workers", "2", check=True).stdout)["results"]
    assert comparable(other) != comparable(one)


def _wait_for(predicate, timeout_s=60.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def _command(*args):
    return dobdrive_command(*args)


def _children(pid):
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def test_ctrl_c_keeps_finished_rows_and_resume_finishes(tmp_path):
    out = tmp_path / "mc.csv"
    # the engine path (--batch off), whose rows land chunk by chunk (a batch lands as one block)
    args = ["sweep", "--samples", "60", "--seed", "11", "--ranges", "speed_kmh=50:90", "mass_kg=1600:3200",
            "--batch", "off", "--out", str(out), "--workers", "2", "--no-progress"]
    proc = subprocess.Popen(_command(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    parts = Path(str(out) + ".parts")
    assert _wait_for(lambda: parts.exists() and any(parts.glob("chunk-*.parquet")))
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "--resume" in err and "Traceback" not in err
    kept = read_results(out)
    assert 0 < len(kept) < 120
    # without --resume or --force the file is refused and left as it is
    digest = hashlib.sha256(out.read_bytes()).hexdigest()
    refused = dobdrive(*args)
    assert refused.returncode == 2 and "exists (use --resume" in refused.stderr
    assert hashlib.sha256(out.read_bytes()).hexdigest() == digest
    resumed = dobdrive(*args, "--resume", check=True)
    assert f"{len(kept)} already done" in resumed.stdout
    rows = read_results(out)
    assert len(rows) == 120 and not Path(str(out) + ".parts").exists()
    clean = json.loads(dobdrive(*args[:-5], "--workers", "2", "--no-progress", "--json", check=True).stdout)["results"]
    assert comparable(rows) == comparable(clean)
    # a resume of a different sweep is refused
    other = dobdrive(*[a if a != "11" else "12" for a in args], "--resume")
    assert other.returncode == 2 and "different sweep" in other.stderr


def test_a_killed_worker_loses_nothing(tmp_path):
    out = tmp_path / "grid.parquet"
    args = ["sweep", "--grid", "speed_kmh=50:90:20", "mass_kg=1600:3200:20", "--controller", "pd+dob", "--batch", "off",
            "--out", str(out), "--workers", "2", "--no-progress", "--json"]
    proc = subprocess.Popen(_command(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert _wait_for(lambda: len(_children(proc.pid)) >= 2)
    time.sleep(1.5)  # let the workers start running cases
    victims = _children(proc.pid)
    os.kill(victims[-1], signal.SIGKILL)
    stdout, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    rows = read_results(out)
    assert len(rows) == 400 and not any(r["error"] for r in rows)
    clean = json.loads(dobdrive(*args[:-6], "--workers", "2", "--no-progress", "--json", check=True).stdout)["results"]
    assert comparable(rows) == comparable(clean)


def test_diverging_and_crashing_cases_are_rows(tmp_path):
    out = tmp_path / "bad.parquet"
    dobdrive("sweep", "--params", "table1", "--grid", "speed_kmh=50:90:2", "--controller", "pd", "--out", str(out),
             "--no-progress", check=True)
    rows = read_results(out)
    assert [r["stable"] for r in rows] == [False, False] and [r["status"] for r in rows] == ["unstable", "unstable"]
    assert all(r["unstable_at_s"] > 0 and r["rms_lateral_m"] is None and r["error"] is None for r in rows)


@pytest.mark.sumo
def test_sumo_host_sweep_same_on_one_and_two_workers_and_a_crash_is_a_row(tmp_path):
    args = ["sweep", "--host", "sumo", "--duration-s", "8", "--grid", "speed_kmh=60:80:2",
            "--controller", "pd+dob", "--no-progress", "--json"]
    one = json.loads(dobdrive(*args, "--workers", "1", check=True).stdout)["results"]
    two = json.loads(dobdrive(*args, "--workers", "2", check=True).stdout)["results"]
    assert all(r["host"] == "sumo" and r["stable"] and r["error"] is None for r in one)
    assert comparable(one) == comparable(two)
    # a case that crashes at run time (a user controller that cannot be built at 80 km/h) is a row with its error
    picky = tmp_path / "picky.py"
    picky.write_text("class Picky:\n    def __init__(self, context):\n        if context.nominal_speed_mps > 20:\n"
                     "            raise ValueError('too fast for me')\n    def reset(self):\n        pass\n"
                     "    def step(self, m):\n        return -0.2 * m.lateral_deviation_m\n")
    crash = json.loads(dobdrive("sweep", "--host", "sumo", "--duration-s", "4", "--grid", "speed_kmh=60:80:2",
                                "--controller", f"{picky}:Picky", "--no-progress", "--json", check=True).stdout)["results"]
    assert crash[0]["error"] is None and crash[0]["stable"] and crash[0]["controller"] == f"{picky}:Picky"
    assert "too fast for me" in crash[1]["error"] and crash[1]["stable"] is None and crash[1]["status"] == "error"
    # another step length than the network's 0.01 s is SUMO's --step-length: the same physics at 20 ms
    slow = json.loads(dobdrive("sweep", "--host", "sumo", "--duration-s", "4", "--grid", "sample_time_s=0.02",
                               "--controller", "pd", "--no-progress", "--json", check=True).stdout)["results"]
    assert slow[0]["status"] == "ok"


def test_dask_local_cluster_gives_the_local_results(tmp_path):
    from distributed import LocalCluster

    args = ["sweep", "--grid", "speed_kmh=50:90:4", "mass_kg=1600:3200:3", "--no-progress", "--json"]
    # the cluster runs every case by the engine; so does the local sweep with --batch off
    local = json.loads(dobdrive(*args, "--workers", "2", "--batch", "off", check=True).stdout)["results"]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      local_directory=str(tmp_path / "dask")) as cluster:
        out = tmp_path / "dask.parquet"
        done = json.loads(dobdrive(*args, "--cluster", cluster.scheduler_address, "--out", str(out), check=True).stdout)
    assert done["backend"] == "dask" and done["workers"] == 2
    assert comparable(read_results(out)) == comparable(local)


@pytest.mark.parametrize("args, message", [
    (["--grid", "speed_kmh=90:50:9"], "grid: speed_kmh min must be <= max"),
    (["--grid", "speed_kmh=50:90:0"], "grid: speed_kmh needs at least 1 point"),
    (["--grid", "warp=1:2:3"], "grid: unknown parameter 'warp'"),
    (["--grid", "speed_kmh=50:90:x"], "grid: speed_kmh point count must be a whole number"),
    (["--grid", "speed_kmh=0:90:3"], "speed_kmh"),
    (["--samples", "5", "--ranges", "mass_kg=3200:1600"], "ranges: mass_kg min must be <= max"),
    (["--samples", "5"], "ranges: --samples needs --ranges"),
    ([], "samples: give --grid"),
    (["--grid", "speed_kmh=50:90:3", "--workers", "0"], "workers: must be >= 1"),
    (["--grid", "speed_kmh=50:90:3", "--workers", "100000"], "workers: must be in [1, "),
    (["--grid", "speed_kmh=50:90:3", "--controller", "nowhere.py:X"], "controller: no file"),
    (["--grid", "speed_kmh=50:90:3", "--controller-option", "zap=1"], "controller-option: 'zap' is not an option"),
    (["--grid", "speed_kmh=50:90:3", "--cluster", "tcp://127.0.0.1:9"], "cluster: cannot reach a Dask scheduler"),
    (["--grid", "speed_kmh=50:90:3", "--out", "/no/such/dir/x.parquet"], "out: folder"),
    (["--grid", "speed_kmh=50:90:3", "--out", "results.txt"], "out: 'results.txt' must end in .parquet or .csv"),
    # issue 23: 2.3 GB and a MemoryError before; the cases are counted before one is built
    (["--grid", "speed_kmh=50:90:1000000", "mass_kg=1600:3200:1000000"],
     "grid: 1,000,000,000,000 cases (speed_kmh 1,000,000 x mass_kg 1,000,000) is more than a sweep may hold, "
     "100,000 cases"),
    (["--samples", "10000000", "--ranges", "speed_kmh=50:90"], "samples: 10,000,000 cases (--samples) is more than"),
])
def test_sweep_bad_input(args, message, tmp_path):
    done = subprocess.run(_command("sweep", "--no-progress", *args), capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and message in done.stderr, done.stderr
    assert "Traceback" not in done.stderr
    assert not list(tmp_path.iterdir())  # nothing written


def test_a_user_controller_runs_in_the_workers_and_the_workers_used_are_reported():
    args = ["sweep", "--grid", "speed_kmh=50:90:3", "--controller", "pd", MY_PD, "--batch", "off", "--no-progress",
            "--json"]
    done = json.loads(dobdrive(*args, "--workers", "8", check=True).stdout)
    rows = done["results"]
    assert done["workers"] == 6  # 3 cases x 2 controllers: 6 runs need no more than 6 processes
    for cid in range(3):
        pd = next(r for r in rows if r["case_id"] == cid and r["controller"] == "pd")
        mine = next(r for r in rows if r["case_id"] == cid and r["controller"] == MY_PD)
        assert mine["rms_lateral_m"] == pytest.approx(pd["rms_lateral_m"], rel=1e-9)
    assert max_workers() == 4 * (os.cpu_count() or 1)


def test_workers_exit_quietly_when_their_parent_dies(tmp_path):
    proc = subprocess.Popen(_command("sweep", "--grid", "speed_kmh=50:90:40", "--batch", "off", "--workers", "2",
                                     "--no-progress"), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert _wait_for(lambda: len(_children(proc.pid)) >= 2)
    time.sleep(2.0)
    workers = _children(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)
    _, err = proc.communicate(timeout=60)  # returns when every writer of the pipe, the workers too, has gone
    assert _wait_for(lambda: not any(Path(f"/proc/{pid}").exists() for pid in workers), 30)
    assert "Traceback" not in err and "BrokenPipeError" not in err, err


def test_batched_rows_equal_the_engine_rows_and_say_which_path_they_took(tmp_path):
    """Issue 15: linear time-invariant runs go through the vectorised batch, the rest through the engine; a
    batched row equals the engine's to 1e-9 relative (see tests/agent/test_batch.py for the reasoning)."""
    args = ["sweep", "--scenario", "paper-crosswind", "--samples", "12", "--seed", "3", "--ranges", "speed_kmh=50:90",
            "mass_kg=1600:3200", "wind_n=0:1000", "actuator_delay_s=0:0.1", "--duration-s", "10",
            "--controller", "pd+dob", "pd+pdob", "--workers", "1", "--no-progress"]
    fast, slow = tmp_path / "auto.parquet", tmp_path / "off.parquet"
    dobdrive(*args, "--out", str(fast), check=True)
    dobdrive(*args, "--batch", "off", "--out", str(slow), check=True)
    auto, off = read_results(fast), read_results(slow)
    assert {r["path"] for r in auto if r["controller"] == "pd+dob"} == {"batch"}
    assert {r["path"] for r in auto if r["controller"] == "pd+pdob"} == {"engine"}  # adapts online
    assert {r["path"] for r in off} == {"engine"}
    for a, b in zip(comparable(auto), comparable(off)):
        for key in ("rms_lateral_m", "max_lateral_m"):
            if b[key] is None:
                assert a[key] is None
            else:
                assert abs(a[key] - b[key]) <= 1e-9 * abs(b[key]), (key, a, b)
        assert {k: v for k, v in a.items() if k not in ("rms_lateral_m", "max_lateral_m")} == \
            {k: v for k, v in b.items() if k not in ("rms_lateral_m", "max_lateral_m")}


def test_a_resume_with_another_batch_path_is_refused(tmp_path):
    """Issue 23: a batched row equals the engine's to 1e-9, not to the bit; a resume that would mix them is refused."""
    out = tmp_path / "grid.parquet"
    args = ["sweep", "--grid", "speed_kmh=50:90:3", "--controller", "pd", "--out", str(out), "--no-progress"]
    dobdrive(*args, "--batch", "off", "--workers", "1", check=True)
    before = out.read_bytes()
    other = dobdrive(*args, "--batch", "auto", "--resume")
    assert other.returncode == 2 and "different sweep" in other.stderr and "--batch" in other.stderr, other.stderr
    assert out.read_bytes() == before
    same = dobdrive(*args, "--batch", "off", "--workers", "1", "--resume", check=True)
    assert "3 already done" in same.stdout


def test_a_run_that_reaches_the_end_of_an_open_road_takes_the_engine_path():
    """The engine ends a run where an open road ends (a note, the RMS up to there); the batch stepped on past it
    (found by the plug-in road work: clothoid-highway at 100 km/h for 130 s, PD RMS 0.0360 batched against
    0.0389 by the engine). Such a run is the engine's now; a run that stays on the road is still batched."""
    def results(duration_s: str, batch: str) -> list[dict]:
        done = dobdrive("sweep", "--scenario", "clothoid-highway", "--host", "none", "--duration-s", duration_s,
                        "--grid", "speed_kmh=100:100:1", "--batch", batch, "--json", "--no-progress", check=True)
        return json.loads(done.stdout)["results"]

    auto, engine = results("130", "auto"), results("130", "off")
    assert [r["path"] for r in auto] == ["engine", "engine"]
    assert [(r["status"], r["rms_lateral_m"]) for r in auto] == [(r["status"], r["rms_lateral_m"]) for r in engine]
    assert [r["path"] for r in results("20", "auto")] == ["batch", "batch"]


def test_the_results_file_is_sorted_by_case_whatever_order_the_chunks_came_in(tmp_path):
    """The consolidated file is in (case_id, controller) order: chunks in that order are taken as they are
    (no sort), others are sorted; checked on the file as pyarrow reads it back."""
    from dobdrive.scenarios.sweep.store import ResultStore

    spec = SweepSpec("paper-ellipse", ("pd+dob", "pd"), grid=(Axis.parse("speed_kmh=60:100:3"),))
    row = {"status": "ok", "stable": True, "rms_lateral_m": 0.01, "max_lateral_m": 0.02, "wall_s": 0.0,
           "host": "none", "plant": "linear", "path": "batch"}
    in_order = [(0, "pd"), (0, "pd+dob"), (1, "pd"), (1, "pd+dob"), (2, "pd"), (2, "pd+dob")]
    for name, chunks in (("ordered", [in_order[:4], in_order[4:]]),
                         ("cases", [in_order[4:], in_order[:4]]),
                         ("controllers", [[in_order[1], in_order[0]], in_order[2:]])):
        store = ResultStore(tmp_path / f"{name}.parquet", spec, ["speed_kmh"])
        for chunk in chunks:
            store.extend([{**row, "case_id": case, "controller": controller, "speed_kmh": 60.0 + 20 * case}
                          for case, controller in chunk])
        store.consolidate()
        rows = read_results(tmp_path / f"{name}.parquet")
        assert [(r["case_id"], r["controller"]) for r in rows] == in_order, name
