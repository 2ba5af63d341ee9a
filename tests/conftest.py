"""Shared test helpers: a SISO loop harness built only from the project's own filters, the CLI runner,
and a session that leaves nothing outside its temporary folders."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from dobdrive.agent.controllers.contract import ControllerContext, Measurement
from dobdrive.agent.filters import DelayLine, DigitalFilter
from dobdrive.agent.params import EQ21
from dobdrive.agent.road import StraightRoad

DT = 0.01


def context(dt: float = DT, vehicle=EQ21, speed_mps: float = 60 / 3.6, road=None) -> ControllerContext:
    """A controller context for loops that have no road (the SISO harness)."""
    return ControllerContext(dt, vehicle, speed_mps, road or StraightRoad())


def simulate_siso_loop(plant_tf, controller, reference, output_disturbance, delay_steps=0):
    """Run ``controller`` against a strictly proper plant ``plant_tf`` (DiscreteTF).

    y_k = G(z) u_delayed + d_k ; u_k = controller.step(m_k) with m_k.lateral_deviation_m = y_k and
    m_k.lateral_reference_m = r_k; u_delayed = z^-N u.  Returns y as an array.
    """
    plant = DigitalFilter(plant_tf)
    delay = DelayLine(delay_steps)
    controller.reset()
    y_out = np.zeros(len(reference))
    for k, (r_k, d_k) in enumerate(zip(reference, output_disturbance)):
        y = plant.output() + d_k
        u = controller.step(Measurement(k * DT, y, y, 0.0, 0.0, 60 / 3.6, r_k))
        plant.step(delay.step(u))
        y_out[k] = y
    return y_out


@pytest.fixture(scope="session", autouse=True)
def isolated_session(tmp_path_factory):
    """Every test session builds its SUMO networks from scratch, as on a new machine, and every tool that
    writes scratch files (Dask) writes them under the session's temporary folder."""
    saved = {key: os.environ.get(key) for key in ("DOBDRIVE_CACHE", "DASK_TEMPORARY_DIRECTORY")}
    os.environ["DOBDRIVE_CACHE"] = str(tmp_path_factory.mktemp("dobdrive-cache"))
    os.environ["DASK_TEMPORARY_DIRECTORY"] = str(tmp_path_factory.mktemp("dask-scratch"))
    yield
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


@pytest.fixture
def siso_loop():
    """The SISO loop harness as a fixture."""
    return simulate_siso_loop


def impulse(n: int) -> np.ndarray:
    """Unit impulse of length n."""
    x = np.zeros(n)
    x[0] = 1.0
    return x


def textbook_single_track_zoh(speed_mps, mass_kg, cf_npr, cr_npr, lf_m, lr_m, inertia_kgm2, preview_m, dt):
    """Independent reference model: the textbook linear single-track car in the path frame, states
    [beta, r, dpsi, y], inputs [steering, curvature], discretised with python-control's ``c2d`` (ZOH), written
    here without dobdrive's model or discretisation.  Returns (Ad, Bd)."""
    import control

    v, m = speed_mps, mass_kg
    cf, cr, lf, lr, inertia, ls = cf_npr, cr_npr, lf_m, lr_m, inertia_kgm2, preview_m
    a = np.array([[-(cr + cf) / (m * v), -1 + (cr * lr - cf * lf) / (m * v * v), 0, 0],
                  [(cr * lr - cf * lf) / inertia, -(cr * lr * lr + cf * lf * lf) / (inertia * v), 0, 0],
                  [0, 1, 0, 0],
                  [v, ls, v, 0]])
    b = np.array([[cf / (m * v), 0], [cf * lf / inertia, 0], [0, -v], [0, -ls * v]])
    sys_d = control.c2d(control.ss(a, b, np.eye(4), np.zeros((4, 2))), dt, "zoh")
    return np.asarray(sys_d.A), np.asarray(sys_d.B)


def textbook_single_track_with_lag(speed_mps, mass_kg, time_constant_s, params=EQ21):
    """Independent reference: the textbook single-track car (the equations of :func:`textbook_single_track_zoh`)
    with the front-wheel angle a first-order lag of ``time_constant_s`` [s], continuous, written here: states
    [beta, r, dpsi, y, delta], inputs [target angle, curvature].  Returns (A, B)."""
    p = params
    v, m, cf, cr, lf, lr, inertia, ls = (speed_mps, mass_kg, p.cornering_stiffness_front_npr,
                                         p.cornering_stiffness_rear_npr, p.cg_to_front_axle_m, p.cg_to_rear_axle_m,
                                         p.yaw_inertia_kgm2, p.preview_distance_m)
    a = np.zeros((5, 5))
    a[:4, :4] = [[-(cr + cf) / (m * v), -1 + (cr * lr - cf * lf) / (m * v * v), 0, 0],
                 [(cr * lr - cf * lf) / inertia, -(cr * lr * lr + cf * lf * lf) / (inertia * v), 0, 0],
                 [0, 1, 0, 0], [v, ls, v, 0]]
    a[:2, 4] = [cf / (m * v), cf * lf / inertia]
    a[4, 4] = -1.0 / time_constant_s
    b = np.zeros((5, 2))
    b[4, 0], b[2, 1], b[3, 1] = 1.0 / time_constant_s, -v, -ls * v
    return a, b


def dobdrive_command(*args) -> list[str]:
    """The installed ``dobdrive`` command (or ``python -m dobdrive.scenarios.cli`` beside this interpreter)."""
    exe = shutil.which("dobdrive")
    return [exe, *args] if exe else [sys.executable, "-m", "dobdrive.scenarios.cli", *args]


def run_dobdrive(*args, check=False, timeout=600, cwd=None, env=None):
    """Run ``dobdrive`` as a user runs it (a subprocess)."""
    return subprocess.run(dobdrive_command(*args), capture_output=True, text=True, timeout=timeout, check=check,
                          cwd=cwd, env=env)


def interrupt_mid_run(args, signum, *, after: float, total: str | None = None, repeat_s: float | None = None,
                      cwd=None, timeout_s: float = 300.0):
    """Start ``dobdrive *args`` (its progress bar on stderr) and send ``signum`` once the bar shows ``after`` or
    more (simulated seconds for ``run``; finished runs for a study, whose bar ends in ``/total``): the interrupt
    lands inside the loop whatever this machine's speed (a fixed sleep lets a fast machine finish first).  The bar
    redraws at most ten times a second, so it may step over ``after``.  With ``repeat_s`` the signal goes again
    every ``repeat_s`` seconds until the process ends.

    Returns
    -------
    (returncode, stdout, stderr, shown)
        ``shown`` is what the bar showed when the first signal went, None if the process ended before that.
    """
    counts = re.compile(rb"\| (\d+(?:\.\d+)?)/" + (re.escape(total.encode()) + rb"\b" if total else b""))
    proc = subprocess.Popen(dobdrive_command(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=cwd)
    err, out = bytearray(), bytearray()
    reached, shown = threading.Event(), []

    def read_stderr() -> None:
        while chunk := proc.stderr.read1(4096):
            err.extend(chunk)
            values = [float(v) for v in counts.findall(err[-400:])]
            if not reached.is_set() and values and values[-1] >= after:
                shown.append(values[-1])
                reached.set()
        reached.set()  # stderr closed: the process ended before the bar got that far

    readers = [threading.Thread(target=read_stderr, daemon=True),
               threading.Thread(target=lambda: out.extend(proc.stdout.read()), daemon=True)]
    for reader in readers:
        reader.start()
    if not reached.wait(timeout_s):
        proc.kill()
        raise AssertionError(f"dobdrive {' '.join(map(str, args))}: the bar did not reach {after} in {timeout_s} s")
    if shown:
        proc.send_signal(signum)
        while repeat_s is not None and proc.poll() is None:
            time.sleep(repeat_s)
            proc.send_signal(signum)  # (Popen sends nothing to a process it has seen end)
    proc.wait(timeout=timeout_s)
    for reader in readers:
        reader.join(timeout_s)
    return proc.returncode, out.decode(), err.decode(errors="replace"), (shown or [None])[0]


def _mount(*args) -> bool:
    return subprocess.run(["mount", *args], capture_output=True).returncode == 0


@contextlib.contextmanager
def read_only_folder(path):
    """``path`` read-only for this machine's processes, root included: a read-only bind mount when root can
    mount, else the permission bits (which bind everyone but root).  Restored on exit."""
    path = str(path)
    if os.geteuid() == 0 and _mount("--bind", path, path):
        try:
            if not _mount("-o", "remount,bind,ro", path, path):
                pytest.skip("cannot remount a bind mount read-only here")
            yield
        finally:
            subprocess.run(["umount", path], capture_output=True)
        return
    modes = {}
    for folder, _, files in os.walk(path):
        for name in [folder, *(os.path.join(folder, f) for f in files)]:
            modes[name] = os.stat(name).st_mode
            os.chmod(name, modes[name] & ~0o222)
    try:
        yield
    finally:
        for name, mode in modes.items():
            os.chmod(name, mode)


def small_tmpfs_command(folder, size: str, command: list[str], files: dict | None = None) -> list[str] | None:
    """``command`` run with a tmpfs of ``size`` mounted on ``folder`` (a real full disk: ENOSPC) that holds
    ``files`` ({name: bytes}) when the command starts, or None where no tmpfs can be mounted.  Root mounts it
    directly (the caller unmounts: :func:`unmount`); anyone else runs the command in a user and mount namespace
    of its own (``unshare -rm``), where the mount dies with the command."""
    import shlex
    import tempfile

    folder = str(folder)
    files = files or {}
    if os.geteuid() == 0:
        if not _mount("-t", "tmpfs", "-o", f"size={size}", "tmpfs", folder):
            return None
        for name, data in files.items():
            with open(os.path.join(folder, name), "wb") as handle:
                handle.write(data)
        return command
    if subprocess.run(["unshare", "-rm", "true"], capture_output=True).returncode != 0:
        return None
    staging = tempfile.mkdtemp(prefix="dobdrive-tmpfs-files-")
    for name, data in files.items():
        with open(os.path.join(staging, name), "wb") as handle:
            handle.write(data)
    copy = f" && cp -p {shlex.quote(staging)}/. {shlex.quote(folder)}/ -r" if files else ""
    return ["unshare", "-rm", "sh", "-c",
            f"mount -t tmpfs -o size={size} tmpfs {shlex.quote(folder)}{copy} && exec {shlex.join(command)}"]


def unmount(folder) -> None:
    """Undo :func:`small_tmpfs_command`'s mount (root only; a namespace's mount is gone with its process)."""
    if os.geteuid() == 0:
        subprocess.run(["umount", str(folder)], capture_output=True)


def plugin_wheel(folder, package: str, source: str, entry_points: str):
    """A real wheel, built here by hand (no build backend needed): ``package`` (one ``__init__.py`` of
    ``source``) with the ``entry_points.txt`` text given; returns its path."""
    import base64
    import hashlib
    import zipfile
    from pathlib import Path

    dist = f"{package}-0.1.dist-info"
    files = {
        f"{package}/__init__.py": source,
        f"{dist}/METADATA": f"Metadata-Version: 2.1\nName: {package.replace('_', '-')}\nVersion: 0.1\n",
        f"{dist}/WHEEL": "Wheel-Version: 1.0\nGenerator: dobdrive-tests\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
        f"{dist}/entry_points.txt": entry_points,
    }
    record = []
    for name, text in files.items():
        digest = base64.urlsafe_b64encode(hashlib.sha256(text.encode()).digest()).rstrip(b"=").decode()
        record.append(f"{name},sha256={digest},{len(text.encode())}")
    files[f"{dist}/RECORD"] = "\n".join(record + [f"{dist}/RECORD,,"]) + "\n"
    wheel = Path(folder) / f"{package}-0.1-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as archive:
        for name, text in files.items():
            archive.writestr(name, text)
    return wheel


def pip_install_target(wheel, site) -> dict:
    """``pip install --target site wheel`` (offline, no dependencies); the environment that puts it on the path."""
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index", "--target", str(site),
                    str(wheel)], check=True, capture_output=True, text=True)
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")]))}
