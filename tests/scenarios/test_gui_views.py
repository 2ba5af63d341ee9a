"""Issue 28 in the gui tier: what a user sees of the follow view, in the native viewer and in a real browser.

The native viewer runs headless on Mesa's software Vulkan, driven through rerun's own viewer client (time
cursor, screenshot); the web viewer runs in Debian's Chromium, headless with SwiftShader, driven by
Playwright.  Pixels are read back from the screenshots: the ego's colour is pd+dob's blue (40, 140, 230),
the other vehicles' boxes are yellow (230, 200, 60).
"""

import glob
import os
import re
import signal
import subprocess
import time

import numpy as np
import pytest
from conftest import dobdrive_command, run_dobdrive

pytestmark = [pytest.mark.sumo, pytest.mark.gui]

EGO_BLUE = (40, 140, 230)
OTHER_YELLOW = (230, 200, 60)
CHROMIUM = "/usr/bin/chromium"
# what the headless browser needs on this closed machine: software GL for WebGL/WebGPU, and nothing that
# reaches out (without the background-networking flags the closed network refuses connections)
CHROMIUM_FLAGS = ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
                  "--disable-sync"]


def _mask(pixels: np.ndarray, color, tolerance: int = 25) -> np.ndarray:
    """Pixels within ``tolerance`` (0-255) of an RGB colour."""
    rgb = pixels[..., :3].astype(float)
    if rgb.max() <= 1.0:
        rgb = rgb * 255.0
    return np.all(np.abs(rgb - np.asarray(color, dtype=float)) <= tolerance, axis=-1)


def _box_length_px(pixels: np.ndarray) -> tuple[int, float]:
    """(length [px], centre column) of the ego's box in a follow view: the columns where the ego's colour spans
    at least 10 px vertically (the box is 1.9 m wide; the trail behind it, the same colour, 0.5 m thick)."""
    ego = _mask(pixels, EGO_BLUE)
    columns = []
    for col in range(ego.shape[1]):
        rows = np.flatnonzero(ego[:, col])
        if len(rows) and rows.max() - rows.min() >= 10:
            columns.append(col)
    return len(columns), float(np.mean(columns)) if columns else float("nan")


def _lavapipe():
    if not glob.glob("/usr/share/vulkan/icd.d/lvp_icd*.json"):
        pytest.skip("gui tier: Mesa's software Vulkan (mesa-vulkan-drivers) is not installed; the viewer cannot draw")


def test_the_native_viewer_shows_the_ego_in_its_lane_among_traffic_at_24_s(tmp_path):
    """Issue 28's measure: the default blueprint of `dobdrive run --scenario traffic-loop --rerun x.rrd` at
    t = 24 s, in the native viewer (1920 x 1080): the follow view shows the ego's box at its centre, at least
    40 px long, with other vehicles in the view."""
    import matplotlib.image

    from dobdrive.scenarios.output.recording import _viewer_binary, free_port

    _lavapipe()
    record = tmp_path / "x.rrd"
    run_dobdrive("run", "--scenario", "traffic-loop", "--rerun", str(record), "--no-progress", check=True)
    from rerun.experimental import ViewerClient

    os.environ.setdefault("XDG_RUNTIME_DIR", "/tmp")
    os.environ["WGPU_BACKEND"] = "vulkan"
    viewer = ViewerClient.spawn(headless=True, port=free_port(), hide_welcome_screen=True,
                                executable_path=_viewer_binary())
    try:
        viewer.open(str(record))
        deadline = time.monotonic() + 60
        while not viewer.get_state().views and time.monotonic() < deadline:
            time.sleep(0.5)
        views = {view.name: view for view in viewer.get_state().views}
        follow = views["pd_dob: following the ego"]
        assert not follow.reports, follow.reports  # nothing the viewer could not draw
        viewer.set_time("sim_time", duration=24.0, play_state="paused")
        time.sleep(1.0)
        (tmp_path / "whole.png").write_bytes(viewer.take_screenshot())
        (tmp_path / "follow.png").write_bytes(viewer.take_screenshot(follow.view_id))
    finally:
        viewer.quit()
    whole = matplotlib.image.imread(tmp_path / "whole.png")
    assert whole.shape[1] >= 1900 and whole[..., :3].std() > 0.05  # the whole window, not a blank frame
    pixels = matplotlib.image.imread(tmp_path / "follow.png")
    length, centre = _box_length_px(pixels)
    assert length >= 40, length
    assert abs(centre - pixels.shape[1] / 2) < 0.05 * pixels.shape[1]  # at the view's centre
    assert _mask(pixels, OTHER_YELLOW).sum() > 30  # other vehicles in the view


def _listening_of(pids) -> set[tuple[str, int]]:
    """(local address as /proc/net writes it, port) of every TCP socket in LISTEN that the processes hold."""
    inodes = set()
    for pid in pids:
        for fd in glob.glob(f"/proc/{pid}/fd/*"):
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as handle:
            for line in handle.readlines()[1:]:
                fields = line.split()
                address, port = fields[1].split(":")
                if fields[3] == "0A" and fields[9] in inodes:
                    found.add((address, int(port, 16)))
    return found


def _listening_on(ports) -> set[int]:
    """The ones of ``ports`` that something listens on (any address)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as handle:
            for line in handle.readlines()[1:]:
                fields = line.split()
                port = int(fields[1].split(":")[1], 16)
                if fields[3] == "0A" and port in ports:
                    found.add(port)
    return found


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        current = todo.pop()
        out.append(current)
        for path in glob.glob(f"/proc/{current}/task/*/children"):
            with open(path) as handle:
                todo += [int(child) for child in handle.read().split()]
    return out


def _serving(command, tmp_path, name):
    """Start a `dobdrive ... --web` and wait until it prints where to open it; (process, URL, (web port, gRPC
    port), stderr file)."""
    err = tmp_path / f"{name}.err"
    with open(err, "w") as handle:  # the child writes into its own copy of the descriptor
        process = subprocess.Popen(dobdrive_command(*command), stdout=subprocess.DEVNULL, stderr=handle,
                                   start_new_session=True)
    deadline = time.monotonic() + 120
    while "then open the same URL there" not in err.read_text():
        assert process.poll() is None, err.read_text()
        assert time.monotonic() < deadline, err.read_text()
        time.sleep(0.2)
    text = err.read_text()
    url = re.search(r"web: open (http://127\.0\.0\.1:\d+/\?url=\S+) in a browser", text).group(1)
    ports = tuple(int(p) for p in re.search(r"ssh -L (\d+):127\.0\.0\.1:\d+ -L (\d+):127", text).groups())
    return process, url, ports, err


def _sees_the_ego(page, shot, timeout_s: float = 90.0) -> np.ndarray:
    """Screenshots of the page until the follow view (the top strip) shows the ego's box; the last one."""
    import matplotlib.image

    deadline = time.monotonic() + timeout_s
    while True:
        page.screenshot(path=str(shot))
        pixels = matplotlib.image.imread(shot)
        strip = pixels[: int(0.4 * pixels.shape[0])]
        if _box_length_px(strip)[0] >= 20 or time.monotonic() > deadline:
            return pixels
        time.sleep(2.0)


def _stopped_by_ctrl_c(process, err, ports, message: str) -> None:
    """Ctrl-C in its terminal: status 130, ``message`` said, no traceback, and nothing listens on the ports."""
    os.killpg(process.pid, signal.SIGINT)
    process.wait(timeout=30)
    text = err.read_text()
    assert process.returncode == 130, text
    assert message in text and "Traceback" not in text, text
    time.sleep(0.5)
    assert not _listening_on(ports)  # the server is gone with it


def test_the_web_viewer_serves_the_run_and_the_file_to_a_real_browser_on_loopback_only(tmp_path):
    """`run --web` and `view FILE --web`: rerun's web viewer on 127.0.0.1 (every socket its server listens on),
    the URL printed with its SSH tunnel, the run streamed into it live (a headless Chromium that opens the URL
    while the run goes shows the follow view with the ego's box, the screenshot non-blank), and Ctrl-C stops
    it, during the run or after it: 130, the ports closed."""
    if not os.path.exists(CHROMIUM):
        pytest.skip("gui tier: Chromium is not installed (apt-get install chromium; .ci/run installs it)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="gui tier: playwright is not installed (pip install "
                                                                 "playwright; the test extra has it)")
    record = tmp_path / "web.rrd"
    # paced at real time for 10 min: the run is still going when the browser shows it (it gives up after 90 s),
    # and Ctrl-C ends it there
    run_args = ["run", "--scenario", "traffic-loop", "--duration-s", "600", "--realtime", "1", "--web",
                "--web-port", "0", "--grpc-port", "0", "--rerun", str(record), "--json"]
    view_args = ["view", str(record), "--web", "--web-port", "0", "--grpc-port", "0"]
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_FLAGS)
        try:
            for name, command in (("run", run_args), ("view", view_args)):
                process, url, ports, err = _serving(command, tmp_path, name)
                try:
                    server = [p for p in _descendants(process.pid) if p != process.pid]
                    assert server  # rerun's server, a child of dobdrive
                    assert _listening_of(server) == {("0100007F", ports[0]), ("0100007F", ports[1])}
                    assert f"ssh -L {ports[0]}:127.0.0.1:{ports[0]} -L {ports[1]}:127.0.0.1:{ports[1]}" in err.read_text()
                    page = browser.new_page(viewport={"width": 1600, "height": 900})
                    page.goto(url)
                    pixels = _sees_the_ego(page, tmp_path / f"{name}.png")
                    if name == "run":  # live: the run has not ended (it cannot have: 600 s paced)
                        assert process.poll() is None and "serving until Ctrl-C" not in err.read_text()
                    elif os.environ.get("DOBDRIVE_WEB_SHOT"):  # the README's picture of the web viewer, loaded
                        time.sleep(10.0)
                        page.screenshot(path=os.environ["DOBDRIVE_WEB_SHOT"])
                    page.close()
                    assert pixels[..., :3].std() > 0.05  # not a blank page
                    length, centre = _box_length_px(pixels[: int(0.4 * pixels.shape[0])])
                    assert length >= 20, f"{name}: no ego box in the follow view ({length} px)"
                    assert abs(centre - pixels.shape[1] / 2) < 0.05 * pixels.shape[1]
                    assert _mask(pixels, (150, 150, 150), 10).sum() > 500  # the lane edges
                finally:
                    _stopped_by_ctrl_c(process, err, ports, "dobdrive: interrupted (" if name == "run" else
                                       "dobdrive: interrupted (the web viewer is stopped)")
        finally:
            browser.close()
    # a run that ends: its results are printed, and the viewer stays up until Ctrl-C
    process, _, ports, err = _serving(["run", "--duration-s", "2", "--web", "--web-port", "0", "--grpc-port", "0",
                                       "--no-progress"], tmp_path, "after")
    deadline = time.monotonic() + 120
    while "serving until Ctrl-C" not in err.read_text():
        assert process.poll() is None and time.monotonic() < deadline, err.read_text()
        time.sleep(0.2)
    assert _listening_on(ports) == set(ports)
    _stopped_by_ctrl_c(process, err, ports, "dobdrive: interrupted (the web viewer is stopped)")
