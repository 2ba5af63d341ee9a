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
