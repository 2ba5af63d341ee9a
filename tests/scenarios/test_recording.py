"""Recordings are real .rrd files, read back and checked (rerun's chunk reader and `rerun rrd verify`)."""

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import interrupt_mid_run, run_dobdrive

from dobdrive.scenarios import load_scenario, run_case
from dobdrive.scenarios.output.recording import (
    check_recording,
    entity_paths,
    read_signal,
    write_recording,
)


def verify(path) -> None:
    rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    done = subprocess.run([rerun, "rrd", "verify", str(path)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_cli_run_records_both_controllers_side_by_side(tmp_path):
    path = tmp_path / "crosswind.rrd"
    out = run_dobdrive("run", "--scenario", "paper-crosswind", "--controller", "pd", "pd+dob", "--json",
                       "--rerun", str(path), check=True)
    summaries = json.loads(out.stdout)
    verify(path)
    entities = entity_paths(path)
    for expected in ("/world/road/lane_edges", "/world/road/reference", "/world/zones/paper-zone",
                     "/world/pd/ego", "/world/pd/trail", "/world/pd_dob/ego", "/signals/lateral_deviation_m/pd",
                     "/signals/lateral_deviation_m/pd_dob", "/signals/steering_rad/pd_dob", "/signals/yaw_rate_rps/pd",
                     "/signals/speed_kmh/pd", "/signals/wind_force_n/pd_dob", "/signals/observer_estimate/pd_dob"):
        assert expected in entities
    # rerun's 2D views draw y downwards: /world carries a static y flip, so the road is drawn with y up
    import rerun.chunk as rrc

    flips = [chunk.to_record_batch().column("Transform3D:scale").to_pylist()
             for chunk in rrc.RrdReader(str(path)).stream() if chunk.entity_path == "/world"]
    assert flips == [[[[1.0, -1.0, 1.0]]]]
    reference = run_case(load_scenario("paper-crosswind"), "pd+dob")
    t, y = read_signal(path, "lateral_deviation_m", "pd_dob")
    assert len(t) == summaries[1]["steps"] == 6000
    np.testing.assert_allclose(t, reference.time_s, atol=1e-9)
    np.testing.assert_array_equal(y, reference.lateral_deviation_m)
    assert np.sqrt(np.mean(y**2)) == pytest.approx(summaries[1]["rms_lateral_m"])
    _, wind = read_signal(path, "wind_force_n", "pd")
    assert wind.max() == 500.0 and wind.min() == 0.0


@pytest.mark.sumo
def test_sumo_recording_has_traffic_and_the_ego_at_20_hz(tmp_path):
    scenario = load_scenario("traffic-loop").with_overrides(duration_s=20.0)
    result = run_case(scenario, "pd+dob", traffic_every=5)
    path = write_recording([result], tmp_path / "traffic.rrd")
    verify(path)
    entities = entity_paths(path)
    assert "/world/traffic/pd_dob" in entities and "/world/pd_dob/ego" in entities
    t, y = read_signal(path, "lateral_deviation_m", "pd_dob")
    np.testing.assert_array_equal(y, result.lateral_deviation_m)
    import rerun.chunk as rrc

    ego_rows = sum(c.num_rows for c in rrc.RrdReader(str(path)).stream()
                   if c.entity_path == "/world/pd_dob/ego" and not c.is_static)  # (the static row is its style)
    assert ego_rows == 2000 // 5
    assert len(result.trace.traffic) == 400 and all(len(v) == 40 for _, v in result.trace.traffic)


def test_a_run_that_ends_early_still_gives_a_valid_recording(tmp_path):
    path = tmp_path / "unstable.rrd"
    out = run_dobdrive("run", "--params", "table1", "--speed-kmh", "90", "--controller", "pd", "--json",
                       "--rerun", str(path), check=True)
    summary = json.loads(out.stdout)
    assert summary["stable"] is False
    verify(path)
    t, _ = read_signal(path, "lateral_deviation_m", "pd")
    assert len(t) == summary["steps"] < 6000


@pytest.mark.sumo
@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupt_flushes_the_recording(tmp_path, sig, status):
    path = tmp_path / "interrupted.rrd"
    returncode, out, err, sim_s = interrupt_mid_run(("run", "--scenario", "traffic-loop", "--rerun", str(path)), sig,
                                                    after=5.0)
    assert sim_s is not None, f"the run ended before its progress showed 5 s: {err}"
    assert returncode == status, err
    assert "Traceback" not in err and "interrupted (the recording holds what was simulated)" in err
    assert "interrupted at t = " in out
    check_recording(path)  # the whole stream reads back (`rerun rrd verify` checks the smaller recordings above)
    t, _ = read_signal(path, "lateral_deviation_m", "pd_dob")
    assert 0 < len(t) < 30_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["interrupted.rrd"]


@pytest.mark.sumo
def test_sigterm_during_the_recording_write_leaves_no_temporary_file(tmp_path):
    """SIGTERM, again and again, until the process ends: the old recording is intact or the new one complete."""
    path = tmp_path / "target.rrd"
    path.write_bytes(b"precious")
    returncode, _, err, sim_s = interrupt_mid_run(("run", "--scenario", "traffic-loop", "--rerun", str(path)),
                                                  signal.SIGTERM, after=5.0, repeat_s=0.05)
    assert sim_s is not None, f"the run ended before its progress showed 5 s: {err}"
    # 143 from dobdrive; a SIGTERM that lands while the interpreter is already shutting down (after every
    # output is written) ends it by the signal itself, which a shell reports as the same 143 (Python: -15)
    assert returncode in (143, -signal.SIGTERM), err
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["target.rrd"]
    if path.read_bytes() != b"precious":
        check_recording(path)


def test_bad_output_paths_and_failed_runs_never_truncate(tmp_path):
    missing = run_dobdrive("run", "--rerun", str(tmp_path / "no" / "x.rrd"))
    assert missing.returncode == 2 and "rerun" in missing.stderr
    existing = tmp_path / "keep.rrd"
    existing.write_bytes(b"precious")
    failed = run_dobdrive("run", "--host", "sumo", "--net-dir", str(tmp_path / "nowhere"), "--rerun", str(existing))
    assert failed.returncode == 2
    assert existing.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.rrd"]  # no temporary file left behind
    view = run_dobdrive("view", str(tmp_path / "absent.rrd"))
    assert view.returncode == 2 and "no recording" in view.stderr
    bad_suffix = run_dobdrive("run", "--rerun", str(tmp_path / "nosuffix"))
    assert bad_suffix.returncode == 2 and "must end in .rrd" in bad_suffix.stderr


def test_view_png_draws_a_recording_and_refuses_a_damaged_one(tmp_path):
    path = tmp_path / "r.rrd"
    run_dobdrive("run", "--scenario", "paper-crosswind", "--controller", "pd", "pd+dob", "--rerun", str(path), check=True)
    png = tmp_path / "r.png"
    run_dobdrive("view", str(path), "--png", str(png), check=True)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    truncated = tmp_path / "truncated.rrd"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    garbage = tmp_path / "garbage.rrd"
    garbage.write_bytes(b"RRF2" + bytes(range(256)) * 8)
    for bad in (truncated, garbage):
        out = run_dobdrive("view", str(bad), "--png", str(tmp_path / "x.png"))
        assert out.returncode == 2 and "damaged or truncated recording" in out.stderr, out.stderr
        assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    assert not (tmp_path / "x.png").exists()


def test_figures_are_written(tmp_path):
    out = tmp_path / "figs"
    done = run_dobdrive("figures", "--out", str(out), check=True)
    from dobdrive.scenarios.studies.paper_figures import FIGURE_NAMES

    for name in FIGURE_NAMES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    assert str(out / "table2.png") in done.stdout
    bad = run_dobdrive("figures", "--out", str(tmp_path / "a" / "b"))
    assert bad.returncode == 2 and "out" in bad.stderr
    assert "figures" in done.stderr  # progress on stderr


def test_connect_streams_the_run_into_a_headless_receiver_sample_for_sample(tmp_path):
    """Issue 14: ``--connect`` into a headless rerun receiver on 127.0.0.1; what it received is the run."""
    from dobdrive.scenarios.output.recording import free_port, start_receiver, stop_receiver

    port = free_port()
    received = tmp_path / "received.rrd"
    receiver = start_receiver(port, received)
    try:
        done = run_dobdrive("run", "--scenario", "paper-crosswind", "--duration-s", "10", "--controller", "pd+dob",
                            "--connect", f"rerun+http://127.0.0.1:{port}/proxy", "--json", "--no-progress")
    finally:
        stop_receiver(receiver)
    assert done.returncode == 0, done.stderr
    reference = run_case(load_scenario("paper-crosswind").with_overrides(duration_s=10.0), "pd+dob")
    t, y = read_signal(received, "lateral_deviation_m", "pd_dob")
    assert len(y) == 1000
    np.testing.assert_array_equal(y, reference.lateral_deviation_m)
    np.testing.assert_allclose(t, reference.time_s, atol=1e-9)


def test_connect_paced_with_a_file_delivers_both(tmp_path):
    """``--connect`` with ``--realtime`` (every 0.25 s block sent as it fills) and ``--rerun FILE``: the receiver
    and the file both hold the whole run."""
    from dobdrive.scenarios.output.recording import free_port, start_receiver, stop_receiver

    port = free_port()
    received, written = tmp_path / "received.rrd", tmp_path / "written.rrd"
    receiver = start_receiver(port, received)
    try:
        done = run_dobdrive("run", "--scenario", "paper-crosswind", "--duration-s", "5", "--controller", "pd+dob",
                            "--connect", f"rerun+http://127.0.0.1:{port}/proxy", "--realtime", "20",
                            "--rerun", str(written), "--json", "--no-progress")
    finally:
        stop_receiver(receiver)
    assert done.returncode == 0, done.stderr
    reference = run_case(load_scenario("paper-crosswind").with_overrides(duration_s=5.0), "pd+dob")
    verify(written)
    for path in (received, written):
        t, y = read_signal(path, "lateral_deviation_m", "pd_dob")
        np.testing.assert_array_equal(y, reference.lateral_deviation_m)
        np.testing.assert_allclose(t, reference.time_s, atol=1e-9)


def test_a_long_run_is_recorded_in_chunks_while_it_goes_and_its_trace_file_holds_every_sample(tmp_path):
    """Issue 23: the full-rate trace is kept only where it is asked for: 11 minutes (66,000 samples, more than
    the 60,000 a run keeps in memory) streamed into the recording in chunks of 2 s (`rerun rrd verify` takes
    time in proportion to a chunk's rows: 12 min for a 20 min run in one chunk a signal, 1.3 s like this), and
    into a Parquet file, every sample."""
    import math

    import pyarrow.compute as pc
    import pyarrow.parquet as pq
    import rerun.chunk as rrc

    from dobdrive.scenarios.output.recording import FILE_BLOCK_S

    record, trace = tmp_path / "long.rrd", tmp_path / "long.parquet"
    out = run_dobdrive("run", "--scenario", "paper-crosswind", "--duration-s", "660", "--controller", "pd+dob",
                       "--rerun", str(record), "--trace", str(trace), "--json", "--no-progress", check=True)
    summary = json.loads(out.stdout)
    verify(record)
    reference = run_case(load_scenario("paper-crosswind").with_overrides(duration_s=660.0), "pd+dob", trace_tail=None)
    t, y = read_signal(record, "lateral_deviation_m", "pd_dob")
    assert len(y) == 66_000
    np.testing.assert_array_equal(y, reference.lateral_deviation_m)
    rows = [chunk.num_rows for chunk in rrc.RrdReader(str(record)).stream()
            if chunk.entity_path == "/signals/lateral_deviation_m/pd_dob" and not chunk.is_static]
    assert max(rows) <= round(FILE_BLOCK_S / 0.01) and sum(rows) == 66_000, rows
    table = pq.read_table(trace)
    assert table.num_rows == 66_000 and set(table.column("run").to_pylist()) == {"pd+dob"}
    mine = table.filter(pc.equal(table.column("run"), "pd+dob"))
    np.testing.assert_array_equal(mine.column("lateral_deviation_m").to_numpy(), reference.lateral_deviation_m)
    np.testing.assert_array_equal(mine.column("time_s").to_numpy(), reference.time_s)
    np.testing.assert_array_equal(mine.column("curvature_1pm").to_numpy(), reference.trace.curvature_1pm)
    y = mine.column("lateral_deviation_m").to_numpy()
    assert summary["rms_lateral_m"] == math.sqrt(math.fsum((y * y).tolist()) / y.size)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.parquet", "long.rrd"]


def test_a_full_disk_costs_the_files_not_the_results(tmp_path):
    """Issue 23: a full disk under `run --rerun` ended in "RuntimeError: File-writer thread shut down prematurely"
    and the run's results were lost. A real full disk: a 2 MB tmpfs (mounted by root, else in a user and mount
    namespace of the command's own, `unshare -rm`). The results are printed, each file that could not be written
    is one line naming it, the older files stay as they were, nothing else is left, and the status is 3."""
    from conftest import dobdrive_command, small_tmpfs_command, unmount

    disk = tmp_path / "disk"
    disk.mkdir()
    record, trace = disk / "x.rrd", disk / "x.parquet"
    command = small_tmpfs_command(disk, "2m", dobdrive_command(
        "run", "--host", "none", "--duration-s", "600", "--rerun", str(record), "--trace", str(trace), "--json",
        "--no-progress"), files={"x.rrd": b"older recording", "x.parquet": b"older trace"})
    if command is None:
        pytest.skip("no tmpfs can be mounted here (neither root nor user namespaces): no real full disk to test on")
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=300)
        left = {p.name: p.read_bytes() for p in disk.iterdir()}
    finally:
        unmount(disk)
    assert done.returncode == 3, done.stderr
    summary = json.loads(done.stdout)
    assert summary["status"] == "ok" and summary["steps"] == 60_000 and summary["rms_lateral_m"] > 0
    lines = done.stderr.strip().splitlines()
    assert lines == [f"dobdrive: rerun: cannot write {str(record)!r} (No space left on device); the older file is intact",
                     f"dobdrive: trace: cannot write {str(trace)!r} (No space left on device); the older file is intact"]
    assert left == {"x.rrd": b"older recording", "x.parquet": b"older trace"}


class _SilentServer:
    """A real TCP server on 127.0.0.1 that accepts and never answers; with ``greet_first`` it answers the first
    connection's HTTP/2 greeting with its SETTINGS (as a gRPC server does) and then goes silent."""

    def __init__(self, greet_first: bool = False) -> None:
        import socket
        import threading

        self.listener = socket.socket()
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(8)
        self.port = self.listener.getsockname()[1]
        self.held = []
        self.greet = greet_first
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                connection, _ = self.listener.accept()
            except OSError:
                return
            self.held.append(connection)
            if self.greet:
                self.greet = False
                connection.recv(33)  # the client preface and its SETTINGS frame
                connection.sendall(b"\x00\x00\x00\x04\x00\x00\x00\x00\x00")

    def close(self) -> None:
        self.listener.close()
        for connection in self.held:
            connection.close()


@pytest.mark.parametrize("server", ["closed port", "silent", "silent after greeting"])
def test_a_viewer_that_cannot_be_reached_costs_the_stream_not_the_run(tmp_path, server):
    """Issue 23: `--connect` to a port where nothing listens waited 13 s and ended in a traceback; to a server that
    accepts and never answers it blocked for as long as the server lived. The stream is a sink: one line within a
    few seconds, the run goes on, its results (and its --rerun file) are written, status 3."""
    from dobdrive.scenarios.output.recording import LIVE_FLUSH_TIMEOUT_S, PROBE_TIMEOUT_S, free_port

    listener = None if server == "closed port" else _SilentServer(greet_first=server == "silent after greeting")
    port = free_port() if listener is None else listener.port
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    record = tmp_path / "kept.rrd"
    started = time.monotonic()
    try:
        done = run_dobdrive("run", "--host", "none", "--duration-s", "5", "--connect", url, "--rerun", str(record),
                            "--json", "--no-progress", timeout=120)
    finally:
        if listener:
            listener.close()
    elapsed = time.monotonic() - started
    assert done.returncode == 3, done.stderr
    assert json.loads(done.stdout)["steps"] == 500
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"dobdrive: connect: {url}" if server == "silent after greeting"
                                                   else f"dobdrive: connect: cannot stream to {url} ("), lines
    reason = {"closed port": f"nothing listens on 127.0.0.1:{port}", "silent": "did not answer within 2 s",
              "silent after greeting": "did not take the stream within 5 s"}[server]
    assert reason in lines[0] and "Traceback" not in done.stderr
    # a few seconds: the probe's 2 s, or the last flush's 5 s, beside the run (about 1 s with the process)
    assert elapsed < PROBE_TIMEOUT_S + LIVE_FLUSH_TIMEOUT_S + 10, elapsed
    check_recording(record)
    t, _ = read_signal(record, "lateral_deviation_m", "pd_dob")
    assert len(t) == 500


@pytest.mark.sumo
def test_the_png_preview_of_a_long_thin_road_is_readable(tmp_path):
    """Issue 23: `view --png` of a double-lane-change recording drew the top-down panel as a strip, its title,
    legend and axis overlapped, and "other vehicles" was in the legend once per run."""
    from dobdrive.scenarios.output.recording import preview_figure

    record = tmp_path / "dlc.rrd"
    run_dobdrive("run", "--scenario", "double-lane-change", "--controller", "pd", "pd+dob", "--rerun", str(record),
                 "--no-progress", check=True)
    fig = preview_figure(record)  # what `view --png` saves
    renderer = fig.canvas.get_renderer()
    world = fig.axes[0]
    legend = world.get_legend()
    names = [text.get_text() for text in legend.get_texts()]
    assert names.count("other vehicles") == 1 and len(names) == len(set(names)) == 3, names
    assert world.get_window_extent(renderer).height >= 150  # pixels: a panel, not a strip
    boxes = {"title": fig._suptitle.get_window_extent(renderer), "legend": legend.get_window_extent(renderer)}
    legend.set_visible(False)  # (an axes' tight box holds its legend: compared apart)
    boxes.update({f"axes {i}": ax.get_tightbbox(renderer) for i, ax in enumerate(fig.axes)})  # with labels, ticks
    legend.set_visible(True)
    for a, box_a in boxes.items():
        for b, box_b in boxes.items():
            assert a >= b or not box_a.overlaps(box_b), (a, b)
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_a_recording_longer_than_an_hour_goes_without_the_footer_that_grows_in_memory(tmp_path):
    """rerun keeps a footer's manifest of every chunk in memory until the file closes (17 MB an hour of one run):
    past 360,000 samples the file is written without it, and still reads back."""
    from dobdrive.scenarios.output.recording import FOOTER_MAX_SAMPLES, LiveRecording

    scenario = load_scenario("paper-ellipse").with_overrides(duration_s=2.0, cases=())
    for planned, footer in ((FOOTER_MAX_SAMPLES, True), (FOOTER_MAX_SAMPLES + 1, False)):
        path = tmp_path / f"{footer}.rrd"
        live = LiveRecording(None, scenario, file_path=path, planned_samples=planned)
        assert live.footer is footer
        run_case(scenario, "pd", sink=live.sink("pd"))
        assert live.close() == []
        check_recording(path)
        assert len(read_signal(path, "lateral_deviation_m", "pd")[0]) == 200
