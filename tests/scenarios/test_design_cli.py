"""``dobdrive design``: the paper's point, the table1 robust design in simulation, plots and bad input."""

import json

import pytest
from conftest import run_dobdrive as dobdrive


def test_design_paper_point_json(tmp_path):
    plot = tmp_path / "design.png"
    out = json.loads(dobdrive("design", "--json", "--plot", str(plot), check=True).stdout)
    assert out["point"] == {**out["point"], "kd": 0.07, "kp": 0.2}
    assert out["point"]["inside"] == {"stable": True, "phase_margin": True, "mixed_sensitivity": False,
                                      "admissible": False}
    nominal = out["point"]["per_plant"]["nominal"]
    assert nominal["phase_margin_deg"] == pytest.approx(24.0, abs=0.3)
    assert nominal["mixed_sensitivity_peak"] > 1.0
    assert out["areas"]["admissible"] > 0 and out["admissible_boundary"]
    suggested = out["suggested"]
    assert suggested["meets"].startswith("stability, phase margin and mixed sensitivity")
    rep = suggested["per_plant"]["nominal"]
    assert rep["stable"] and 20 <= rep["phase_margin_deg"] <= 80 and rep["mixed_sensitivity_peak"] < 1
    assert plot.stat().st_size > 20_000 and plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out["elapsed_s"] > 0  # reported; the 4-vertex speed figure is measured by `dobdrive bench`
    scaled = json.loads(dobdrive("design", "--pd-form", "backward-ts", "--json", check=True).stdout)
    assert scaled["point"]["per_plant"]["nominal"]["phase_margin_deg"] == pytest.approx(100.8, abs=0.3)
    assert scaled["point"]["inside"]["phase_margin"] is False


def test_table1_design_is_stable_at_all_corners_in_simulation():
    """The paper's gains destabilise table1 at every corner; the suggested robust PD does not."""
    out = json.loads(dobdrive("design", "--params", "table1", "--vertices", "--table2", "--json", check=True).stdout)
    assert set(out["point"]["per_plant"]) == {"a", "b", "c", "d"}
    assert not any(rep["stable"] for rep in out["point"]["per_plant"].values())
    rows = out["table2"]
    assert [r["corner"] for r in rows] == ["a", "b", "c", "d"]
    for row in rows:
        pd, dob = row["controllers"]["pd"], row["controllers"]["pd+dob"]
        assert pd["stable"] and dob["stable"], row
        assert pd["rms_lateral_m"] < 0.05 and dob["rms_lateral_m"] < pd["rms_lateral_m"]
    kd, kp = out["suggested"]["kd"], out["suggested"]["kp"]
    # and the same gains from the table2 command (linear plant, no SUMO) agree
    again = json.loads(dobdrive("table2", "--params", "table1", "--kd", f"{kd!r}", "--kp", f"{kp!r}",
                                "--host", "none", "--json", check=True).stdout)
    for a, b in zip(rows, again):
        assert a["controllers"]["pd"]["rms_lateral_m"] == pytest.approx(b["controllers"]["pd"]["rms_lateral_m"], rel=1e-9)


@pytest.mark.sumo
def test_table1_design_in_sumo():
    out = json.loads(dobdrive("design", "--params", "table1", "--vertices", "--json", check=True).stdout)
    kd, kp = out["suggested"]["kd"], out["suggested"]["kp"]
    rows = json.loads(dobdrive("table2", "--params", "table1", "--kd", f"{kd!r}", "--kp", f"{kp!r}",
                               "--json", check=True).stdout)
    for row in rows:
        assert row["host"] == "sumo"
        assert row["controllers"]["pd"]["stable"] and row["controllers"]["pd+dob"]["stable"], row


@pytest.mark.parametrize("args, message", [
    (["--pm", "80", "20"], "pm: need 0 <= min < max"),
    (["--pm", "20", "20"], "pm: need 0 <= min < max"),
    (["--ws", "0", "4", "5"], "ws: l must be a positive number"),
    (["--wt", "0.2", "-1.8", "120"], "wt: h must be a positive number"),
    (["--plant-num", "1", "0.5", "--plant-den", "1", "-0.5"], "plant: must be strictly proper"),
    (["--plant-num", "1", "0", "0", "--plant-den", "1", "-0.5"], "plant: transfer function: improper"),
    (["--plant-num", "1"], "plant_num: give --plant-num and --plant-den together"),
    (["--vertices", "--box-grid", "2", "--frequencies", "10"], "frequencies: must be [50, 200000]"),
    (["--plot", "/no/such/folder/x.png"], "plot: folder"),
])
def test_design_bad_input(args, message):
    out = dobdrive("design", *args)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [f"dobdrive: error: {out.stderr.split('error: ', 1)[1].strip()}"]
    assert message in out.stderr and "Traceback" not in out.stderr
