"""The dobdrive command line, run as a user runs it (subprocess of the installed script)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import run_dobdrive as dobdrive

REPO = Path(__file__).resolve().parents[2]


def test_run_json_has_the_summary():
    out = dobdrive("run", "--scenario", "paper-ellipse", "--controller", "pd+dob", "--speed-kmh", "90",
                   "--mass-kg", "3200", "--json", check=True)
    summary = json.loads(out.stdout)
    for key in ("stable", "rms_lateral_m", "max_lateral_m", "steps", "wall_s"):
        assert key in summary
    assert summary["stable"] is True and summary["steps"] == 6000
    assert summary["speed_kmh"] == 90 and summary["mass_kg"] == 3200


def test_run_unstable_is_a_result():
    out = dobdrive("run", "--params", "table1", "--speed-kmh", "90", "--controller", "pd", "--json", check=True)
    summary = json.loads(out.stdout)
    assert summary["stable"] is False and summary["unstable_at_s"] > 0 and summary["rms_lateral_m"] is None
    text = dobdrive("run", "--params", "table1", "--speed-kmh", "90", "--controller", "pd", check=True).stdout
    assert "unstable at t = " in text and "nan" not in text.lower()


def test_table2_json_rows():
    rows = json.loads(dobdrive("table2", "--json", check=True).stdout)
    assert [(r["speed_kmh"], r["mass_kg"]) for r in rows] == [(50, 1600), (50, 3200), (90, 1600), (90, 3200)]
    for row in rows:
        assert {"pd_rms_m", "pd_dob_rms_m", "paper_pd_rms_m", "paper_pd_dob_rms_m"} <= set(row)
        assert row["pd_dob_rms_m"] <= 0.55 * row["pd_rms_m"]
    text = dobdrive("table2", check=True).stdout
    assert "0.0384" in text and "paper" in text


def test_discretize_json():
    out = json.loads(dobdrive("discretize", "--json", check=True).stdout)
    assert set(out) >= {"Gn_z", "Q_dob_z", "Q_cdob_z"}
    assert round(out["Gn_z"]["num"][0], 5) == 0.04867 and out["Gn_z"]["den"][0] == 1.0
    assert round(out["Q_cdob_z"]["num"][1], 5) == 0.06461


def test_bench_json():
    out = json.loads(dobdrive("bench", "--steps", "5000", "--repeat", "1", "--json", check=True).stdout)
    assert out["steps_per_s"] > 0 and out["table2_wall_s"] > 0


@pytest.mark.parametrize(
    "args, field",
    [
        (("run", "--speed-kmh", "0"), "speed_kmh"),
        (("run", "--speed-kmh", "-50"), "speed_kmh"),
        (("run", "--mass-kg", "0"), "mass_kg"),
        (("run", "--delay-s", "-0.1"), "actuator_delay_s"),
        (("run", "--delay-s", "0.015"), "actuator_delay_s"),
        (("run", "--controller", "lqr"), "--controller"),
        (("run", "--scenario", "nope"), "scenario"),
        (("run", "--params", "table9"), "--params"),
        (("run", "--speed-kmh", "fast"), "speed_kmh"),
        (("run", "--wind-n", "100"), "wind_n"),
        (("frobnicate",), "command"),
    ],
)
def test_bad_input_is_one_line_exit_2(args, field):
    out = dobdrive(*args)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith("dobdrive: error:") and field in lines[0]
    assert "Traceback" not in out.stderr


def test_malformed_scenario_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[vehicle]\nspeed_kmh = 60\ncolour = "red"\n')
    out = dobdrive("run", "--scenario", str(bad))
    assert out.returncode == 2 and "vehicle.colour: unknown key" in out.stderr


@pytest.mark.parametrize("script", sorted((REPO / "scenarios" / "examples").glob("*.py")), ids=lambda p: p.name)
def test_examples_run_as_they_are(script, tmp_path):
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip()


@pytest.mark.parametrize(
    "args, field",
    [
        (("run", "--rerun", "/proc/dobdrive-test.rrd"), "rerun"),
        (("net", "build", "--out", "/proc/dobdrive-net"), "out"),
        (("figures", "--out", "/proc/dobdrive-figures"), "out"),
        (("delay-study", "--plot", "/proc/dobdrive.png"), "plot"),
        (("view", "/etc/hostname"), "not a rerun recording"),
        (("run", "--scenario", "paper-crosswind", "--wind-n", "1e9"), "force_n"),
    ],
)
def test_unwritable_outputs_and_bad_files_fail_before_running(args, field):
    out = dobdrive(*args)
    assert out.returncode == 2 and out.stdout == ""
    assert len(out.stderr.strip().splitlines()) == 1 and field in out.stderr and "Traceback" not in out.stderr
