"""Tier 2: the design's suggestion behind the real actuator, run in the engine (issue 25, section 2).

``dobdrive design --vertices --actuator autoware-sample`` suggests a PD (mixed sensitivity dropped); the test
takes that suggestion as a user would (the JSON) and drives ``real-car`` with it: the PD alone and with the DOB
whose nominal model includes the actuator, at the four corners, limits and sensor noise included.  The design
claims stability from a linear loop analysis; the engine run is the check that it holds in simulation.
"""

import json

from conftest import run_dobdrive as dobdrive

CORNERS = ("a", "b", "c", "d")


def _suggestion() -> tuple[float, float]:
    out = json.loads(dobdrive("design", "--vertices", "--actuator", "autoware-sample", "--json", check=True).stdout)
    suggested = out["suggested"]
    assert suggested["relaxed"] == ["mixed sensitivity"]
    return suggested["kp"], suggested["kd"]


def test_the_suggested_pd_and_its_dob_are_stable_on_the_real_car_at_every_corner():
    kp, kd = _suggestion()
    rows = json.loads(dobdrive("table2", "--scenario", "real-car", "--host", "none", "--controller", "pd", "pd+dob",
                               "--kp", repr(kp), "--kd", repr(kd), "--nominal-model", "with-actuator", "--json",
                               "--no-progress", check=True).stdout)
    assert [row["corner"] for row in rows] == list(CORNERS)
    for row in rows:
        pd, dob = row["controllers"]["pd"], row["controllers"]["pd+dob"]
        assert pd["stable"] and dob["stable"], (row["corner"], pd["event"], dob["event"])
        # the DOB still helps behind the actuator: the PD that survives it has almost no gain (metres of steady
        # cornering error), and the observer removes most of it (measured 0.06-0.11; the paper's ideal car 0.51)
        assert dob["rms_lateral_m"] < 0.5 * pd["rms_lateral_m"], row["corner"]


def test_the_papers_pd_is_unstable_on_the_real_car():
    """The reason for the design: the paper's gains (kp 0.2, kd 0.07: 0.04-0.07 m on the ideal car) diverge behind the actuator."""
    rows = json.loads(dobdrive("table2", "--scenario", "real-car", "--host", "none", "--controller", "pd", "--json",
                               "--no-progress", check=True).stdout)
    assert not any(row["controllers"]["pd"]["stable"] for row in rows)
