"""Issue 14, the gui tier: ``--gui`` runs the scenario in sumo-gui through TraCI, under Xvfb here.

The physics is the same as with libsumo: the RMS equals the libsumo run's to
1e-9 (the same SUMO build, the same calls; only the transport differs).
"""

import json
import os
import shutil
import subprocess
import time

import pytest
from conftest import run_dobdrive

pytestmark = [pytest.mark.sumo, pytest.mark.gui]


@pytest.fixture(scope="module")
def display():
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        pytest.skip("gui tier: Xvfb is not installed (apt-get install xvfb; .ci/run installs it)")
    number = 97
    process = subprocess.Popen([xvfb, f":{number}", "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 10
    while not os.path.exists(f"/tmp/.X11-unix/X{number}") and time.monotonic() < deadline:
        time.sleep(0.1)
    yield f":{number}"
    process.terminate()
    process.wait(timeout=10)


def test_gui_equals_libsumo(display):
    args = ["run", "--scenario", "paper-crosswind", "--host", "sumo", "--duration-s", "5", "--controller", "pd+dob",
            "--json", "--no-progress"]
    libsumo = json.loads(run_dobdrive(*args, check=True).stdout)
    env = {**os.environ, "DISPLAY": display, "LIBGL_ALWAYS_SOFTWARE": "1"}
    done = run_dobdrive(*args, "--gui", env=env)
    assert done.returncode == 0, done.stderr
    gui = json.loads(done.stdout)
    assert gui["steps"] == libsumo["steps"] == 500
    assert gui["rms_lateral_m"] == pytest.approx(libsumo["rms_lateral_m"], rel=1e-9)


def test_gui_without_a_display_is_one_line():
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    done = run_dobdrive("run", "--host", "sumo", "--gui", "--duration-s", "1", "--no-progress", env=env)
    assert done.returncode == 2 and "no display" in done.stderr and "Traceback" not in done.stderr


def test_screenshot_saves_the_view_following_the_ego(display, tmp_path):
    """``--screenshot`` asks sumo-gui (over TraCI) for its own picture of the view: the ego is drawn, red, at the
    centre of the view that tracks it."""
    import matplotlib.image

    shot = tmp_path / "shot.png"
    env = {**os.environ, "DISPLAY": display, "LIBGL_ALWAYS_SOFTWARE": "1"}
    done = run_dobdrive("run", "--scenario", "paper-crosswind", "--host", "sumo", "--gui", "--duration-s", "3",
                        "--screenshot", str(shot), "--screenshot-at", "2", "--json", "--no-progress", env=env)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["screenshot"] == str(shot)
    assert not list(tmp_path.glob(".*partial*"))  # written under a temporary name, then renamed
    pixels = matplotlib.image.imread(shot)[..., :3]
    height, width = pixels.shape[:2]
    assert width > 1000 and height > 600  # the window's canvas, not a thumbnail
    centre = pixels[height // 2 - 60:height // 2 + 60, width // 2 - 60:width // 2 + 60]
    red = (centre[..., 0] > 0.7) & (centre[..., 1] < 0.3) & (centre[..., 2] < 0.3)
    assert red.sum() > 20, "no red ego at the centre of the tracked view"
    everywhere = (pixels[..., 0] > 0.7) & (pixels[..., 1] < 0.3) & (pixels[..., 2] < 0.3)
    assert red.sum() >= 0.8 * everywhere.sum()  # and nowhere else


def test_screenshot_bad_input_is_one_line(display, tmp_path):
    env = {**os.environ, "DISPLAY": display, "LIBGL_ALWAYS_SOFTWARE": "1"}
    base = ["run", "--scenario", "paper-crosswind", "--host", "sumo", "--duration-s", "3", "--no-progress"]
    cases = [
        (["--screenshot", str(tmp_path / "a.png")], "add --host sumo --gui"),
        (["--gui", "--screenshot", str(tmp_path / "a.png"), "--screenshot-at", "9"], "screenshot_at_s: must be in [0, 3] s"),
        (["--gui", "--screenshot-at", "1"], "give --screenshot FILE.png"),
        (["--gui", "--screenshot", str(tmp_path / "a.jpg")], "must end in .png"),
        (["--gui", "--screenshot", str(tmp_path / "absent" / "a.png")], "does not exist"),
    ]
    for extra, message in cases:
        done = run_dobdrive(*base, *extra, env=env)
        assert done.returncode == 2, (extra, done.stderr)
        assert message in done.stderr and "Traceback" not in done.stderr, (extra, done.stderr)
        assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert not list(tmp_path.iterdir())


def _listening_addresses(port: int) -> set[str]:
    """Local IPv4/IPv6 addresses (hex, as /proc/net/tcp* writes them) in state LISTEN on ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        with open(table) as handle:
            for line in handle.readlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                address, hex_port = local.split(":")
                if state == "0A" and int(hex_port, 16) == port:
                    found.add(address)
    return found


def test_view_spawns_the_viewer_on_loopback_only(display):
    """``--view`` starts the native viewer (wgpu on Mesa's software Vulkan here), waits until it listens, streams
    the run into it and leaves it open; it listens on 127.0.0.1 and nowhere else."""
    import glob
    import re
    import signal

    if not glob.glob("/usr/share/vulkan/icd.d/lvp_icd*.json"):
        pytest.skip("gui tier: Mesa's software Vulkan (mesa-vulkan-drivers) is not installed; the viewer cannot draw")
    env = {**os.environ, "DISPLAY": display, "WGPU_BACKEND": "vulkan", "XDG_RUNTIME_DIR": "/tmp"}
    done = run_dobdrive("run", "--scenario", "paper-crosswind", "--duration-s", "5", "--view", "--json",
                        "--no-progress", env=env)
    found = re.search(r"rerun\+http://127\.0\.0\.1:(\d+)/proxy \(pid (\d+)", done.stderr)
    assert done.returncode == 0 and found, done.stderr
    port, pid = int(found.group(1)), int(found.group(2))
    try:
        assert json.loads(done.stdout)["steps"] == 500
        assert _listening_addresses(port) == {"0100007F"}  # 127.0.0.1, and no other address
    finally:
        os.killpg(pid, signal.SIGTERM)
