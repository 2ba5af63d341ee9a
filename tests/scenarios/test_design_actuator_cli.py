"""``dobdrive design --actuator``: the design behind the steering actuator as a user runs it (JSON, text, plot,
the relaxation, no stabilising PD, bad input)."""

import json

import pytest
from conftest import run_dobdrive as dobdrive


def test_design_with_the_autoware_sample_actuator(tmp_path):
    plot = tmp_path / "design-actuator.png"
    out = json.loads(dobdrive("design", "--vertices", "--actuator", "autoware-sample", "--json", "--plot", str(plot),
                              check=True).stdout)
    actuator = out["actuator"]
    assert actuator["dead_time_steps"] == 24 and actuator["time_constant_s"] == 0.27
    assert actuator["not_in_design"] == ["angle_limit_rad", "rate_limit_rps"]
    assert out["all_constraints_met"] is False and out["relaxed"] == ["mixed sensitivity"]
    assert out["areas"]["admissible"] == 0.0 and out["areas"]["phase_margin"] > 0.0
    assert out["without_actuator"]["areas"]["stable"] > 1000 * out["areas"]["stable"]
    assert out["without_actuator"]["areas"]["admissible"] > 0.0
    suggested = out["suggested"]
    assert suggested["meets"] == "stability and phase margin in [20, 80] deg" and suggested["all_constraints"] is False
    assert set(suggested["per_plant"]) == {"a", "b", "c", "d"}
    for rep in suggested["per_plant"].values():
        assert rep["stable"] and 20.0 <= rep["phase_margin_deg"] <= 80.0 and rep["mixed_sensitivity_peak"] > 1.0
    assert not any(rep["stable"] for rep in out["point"]["per_plant"].values())  # the paper's gains
    assert plot.stat().st_size > 20_000 and plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_design_with_the_actuator_box_and_key_value_words():
    out = json.loads(dobdrive("design", "--vertices", "--actuator", "time_constant_s=0.27", "dead_time_s=0.24",
                              "--actuator-box", "time_constant_s=0.2:0.35", "dead_time_s=0.2:0.3", "--json",
                              check=True).stdout)
    assert out["actuator"]["box"] == {"time_constant_s": [0.2, 0.35], "dead_time_s": [0.2, 0.3]}
    per_plant = out["suggested"]["per_plant"]
    assert len(per_plant) == 16 and "d tau=0.35 Td=0.3" in per_plant
    assert all(rep["stable"] for rep in per_plant.values())


def test_design_says_when_no_pd_stabilises():
    """table1 (oversteering, open-loop unstable at b, c, d) behind the autoware-sample actuator."""
    out = dobdrive("design", "--params", "table1", "--vertices", "--actuator", "autoware-sample", check=True).stdout
    assert "suggested: nothing: no PD in the window stabilises every plant" in out
    for corner in "bcd":
        assert f"    {corner}: no PD in the window stabilises it; the smallest closed-loop spectral radius" in out
    assert "NO PD meets every constraint" in out


@pytest.mark.parametrize("args, message", [
    (["--actuator", "autoware-sample", "--actuator-box", "time_constant_s=0.35:0.2"],
     "actuator_box.time_constant_s: need min <= max (got 0.35:0.2)"),
    (["--actuator-box", "speed_kmh=50:90"], "actuator_box: 'speed_kmh' is not an actuator field"),
    (["--actuator-box", "angle_limit_rad=0.5:1"], "actuator_box.angle_limit_rad: nonlinear"),
    (["--actuator", "dead_time_s=0.245"], "actuator.dead_time_s: must be a whole number of samples of 0.01 s"),
    (["--actuator", "autoware-sample", "--actuator-box", "dead_time_s=0.2:0.305"],
     "actuator_box.dead_time_s: must be a whole number of samples"),
    (["--actuator", "autoware-sample", "--sample-time-s", "0.07"],
     "actuator.dead_time_s: must be a whole number of samples of 0.07 s"),
    (["--actuator", "no-such-preset"], "actuator: unknown preset 'no-such-preset'"),
    (["--actuator", "stiffness=3"], "actuator: unknown key 'stiffness'"),
    (["--actuator", "autoware-sample", "--table2"], "table2: --table2 runs the ideal car's Table II"),
    (["--actuator", "autoware-sample", "--plant-num", "1", "--plant-den", "1", "-1"],
     "plant_num: a given G(z) excludes --actuator"),
])
def test_design_actuator_bad_input(tmp_path, args, message):
    plot = tmp_path / "kept.png"
    plot.write_bytes(b"already here")
    out = dobdrive("design", *args, "--plot", str(plot))
    assert out.returncode == 2, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and out.stderr.startswith("dobdrive: error: ")
    assert message in out.stderr and "Traceback" not in out.stderr
    assert plot.read_bytes() == b"already here"


def test_design_actuator_from_a_toml_file(tmp_path):
    path = tmp_path / "steering.toml"
    path.write_text("[actuator]\ndead_time_s = 0.105\ntime_constant_s = 0.1\n", encoding="utf-8")
    out = dobdrive("design", "--actuator", str(path))
    assert out.returncode == 2 and "actuator.dead_time_s: must be a whole number of samples" in out.stderr
    path.write_text("[actuator]\ndead_time_s = 0.1\ntime_constant_s = 0.1\n", encoding="utf-8")
    data = json.loads(dobdrive("design", "--actuator", str(path), "--json", check=True).stdout)
    assert data["actuator"]["name"] == "steering" and data["actuator"]["dead_time_steps"] == 10
    assert data["actuator"]["not_in_design"] == [] and set(data["suggested"]["per_plant"]) == {"nominal"}
