"""Shared test helpers: a SISO loop harness built only from the project's own filters."""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest

from agent.filters import DelayLine, DigitalFilter


def simulate_siso_loop(plant_tf, controller, reference, output_disturbance, delay_steps=0):
    """Run ``controller`` against a strictly proper plant ``plant_tf`` (DiscreteTF).

    y_k = G(z) u_delayed + d_k ; u_k = controller.step(y_k, r_k); u_delayed = z^-N u.
    Returns y as an array.
    """
    plant = DigitalFilter(plant_tf)
    delay = DelayLine(delay_steps)
    controller.reset()
    y_out = np.zeros(len(reference))
    for k, (r_k, d_k) in enumerate(zip(reference, output_disturbance)):
        y = plant.output() + d_k
        u = controller.step(y, r_k)
        plant.step(delay.step(u))
        y_out[k] = y
    return y_out


@pytest.fixture(scope="session", autouse=True)
def fresh_network_cache(tmp_path_factory):
    """Every test session builds its SUMO networks from scratch, as on a new machine."""
    import os

    previous = os.environ.get("DOBDRIVE_CACHE")
    os.environ["DOBDRIVE_CACHE"] = str(tmp_path_factory.mktemp("dobdrive-cache"))
    yield
    if previous is None:
        os.environ.pop("DOBDRIVE_CACHE", None)
    else:
        os.environ["DOBDRIVE_CACHE"] = previous


@pytest.fixture
def siso_loop():
    """The SISO loop harness as a fixture."""
    return simulate_siso_loop


def impulse(n: int) -> np.ndarray:
    """Unit impulse of length n."""
    x = np.zeros(n)
    x[0] = 1.0
    return x


def run_dobdrive(*args, check=False, timeout=600):
    """Run the installed ``dobdrive`` command (or ``python -m scenarios.cli`` beside this interpreter)."""
    exe = shutil.which("dobdrive")
    cmd = [exe, *args] if exe else [sys.executable, "-m", "scenarios.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=check)
