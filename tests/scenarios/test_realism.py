"""A car that behaves like a real one (issue 24): the issue's table pinned against an independent closed loop
(python-control), the same sensor noise on both hosts, CommonRoad's grip limit in the engine in both directions,
friction zones, the batch with an actuator, the realism study."""

import json
import math

import numpy as np
import pytest
from conftest import run_dobdrive as dobdrive
from conftest import textbook_single_track_with_lag

from dobdrive.scenarios import load_scenario, run_case

CORNERS = {"a": (50.0, 1600.0), "b": (50.0, 3200.0), "c": (90.0, 1600.0), "d": (90.0, 3200.0)}
DT = 0.01


def _ellipse_curvature(arc_length_m, a=500.0, b=300.0):
    """The pinned ellipse's curvature at arc lengths from (a, 0), counter-clockwise: a dense parametrisation and
    its cumulative arc length, written here (not dobdrive's road)."""
    t = np.linspace(0.0, 2 * np.pi, 2_000_001)
    speed = np.hypot(a * np.sin(t), b * np.cos(t))
    s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))])
    kappa = a * b / speed**3
    return np.interp(np.mod(arc_length_m, s[-1]), s, kappa)


def _plant_with_actuator(speed, mass, tau, dead_steps):
    """The textbook car with the steering lag (tests/conftest.py), ZOH (python-control), output y; the dead time
    comes as z^-N in the loop."""
    import control

    a, b = textbook_single_track_with_lag(speed, mass, tau)
    return control.c2d(control.ss(a, b, [[0, 0, 0, 1, 0]], [[0, 0]]), DT, "zoh"), dead_steps


def _pd_loop_radius(speed, mass, tau, dead_steps, kp=0.2, kd=0.07):
    """Spectral radius of the paper's PD (backward form) around the car with the actuator (python-control)."""
    import control

    plant, n = _plant_with_actuator(speed, mass, tau, dead_steps)
    steering = control.ss(plant.A, plant.B[:, :1], plant.C, plant.D[:, :1], DT)
    delay = control.tf([1.0], [1.0] + [0.0] * n, DT) if n else 1
    pd = control.tf([kp + kd, -kd], [1.0, 0.0], DT)
    loop = control.feedback(pd * delay * steering, 1)
    return float(np.max(np.abs(control.poles(loop))))


def _pd_reference_rms(speed, mass, tau, steps=6000, kp=0.2, kd=0.07):
    """The paper's PD on the ellipse, from rest, the car with the lag (python-control's ZOH): RMS of y."""
    plant, _ = _plant_with_actuator(speed, mass, tau, 0)
    ad, bd = np.asarray(plant.A), np.asarray(plant.B)
    x, last, total = np.zeros(5), 0.0, 0.0
    kappa = _ellipse_curvature(np.arange(steps) * speed * DT)
    for k in range(steps):
        total += x[3] ** 2
        error = -x[3]
        u = kp * error + kd * (error - last)
        last = error
        x = ad @ x + bd @ np.array([u, kappa[k]])
    return math.sqrt(total / steps)


def test_a_lag_of_0_1_s_pins_the_issues_table():
    """--actuator time_constant_s=0.1: pd at corner a RMS 0.045 m (the independent loop's, to its conditioning:
    two matrix exponentials and two curvature lookups, 1e-6), unstable at c and d (and the independent loop's
    poles leave the unit circle there, stay inside at a and b)."""
    base = load_scenario("paper-ellipse").with_overrides(actuator=["time_constant_s=0.1"], cases=())
    for name, (speed, mass) in CORNERS.items():
        result = run_case(base.with_overrides(speed_kmh=speed, mass_kg=mass), "pd")
        radius = _pd_loop_radius(speed / 3.6, mass, 0.1, 0)
        if name in ("c", "d"):
            assert result.summary["status"] == "unstable" and radius > 1.0, (name, radius)
        else:
            assert result.summary["stable"] and radius < 1.0, (name, radius)
    corner_a = run_case(base.with_overrides(speed_kmh=50.0, mass_kg=1600.0), "pd")
    assert corner_a.rms_lateral_m == pytest.approx(0.045, abs=0.0005)
    assert corner_a.rms_lateral_m == pytest.approx(_pd_reference_rms(50 / 3.6, 1600.0, 0.1), rel=1e-6)


def test_autoware_samples_actuator_and_sensors_break_the_classic_controllers_at_every_corner():
    """The issue's last row: pd, pd+dob, lqr and stanley unstable at every corner; the PD's linear loop with the
    lag and the 24-sample dead time has poles outside the unit circle at every corner (python-control)."""
    base = load_scenario("paper-ellipse").with_overrides(actuator="autoware-sample", sensors="autoware-sample",
                                                         cases=())
    for name, (speed, mass) in CORNERS.items():
        assert _pd_loop_radius(speed / 3.6, mass, 0.27, 24) > 1.0, name
        for controller in ("pd", "pd+dob", "lqr", "stanley"):
            result = run_case(base.with_overrides(speed_kmh=speed, mass_kg=mass), controller)
            assert result.summary["status"] == "unstable", (name, controller, result.summary["status"])


def test_the_batch_runs_the_actuators_linear_part_as_the_engine_does():
    from dobdrive.agent.batch import batchable, run_batch
    from dobdrive.agent.engine import run
    from dobdrive.scenarios.api import build_case

    base = load_scenario("paper-ellipse").with_overrides(actuator=["time_constant_s=0.05", "dead_time_s=0.03"],
                                                         speed_kmh=50.0, mass_kg=1600.0, cases=())
    cases = [build_case(base, name).case for name in ("pd", "pd+dob")]
    assert all(batchable(case) for case in cases)
    assert not batchable(build_case(base.with_overrides(actuator="autoware-sample"), "pd").case)  # limits
    assert not batchable(build_case(base.with_overrides(sensors="autoware-sample"), "pd").case)  # noise
    rows = run_batch(cases, processes=1)
    for row, name in zip(rows, ("pd", "pd+dob")):
        trace, _, _ = run(build_case(base, name).case)
        # the batch's products against the engine's scalar sums: rounding reordered over 6000 samples
        assert row.rms_lateral_m == pytest.approx(float(np.sqrt(np.mean(trace.lateral_deviation_m**2))), rel=1e-10)


@pytest.mark.sumo
def test_the_same_seed_gives_the_same_run_on_both_hosts():
    """The linear plant with autoware-sample sensors: SUMO and no SUMO see the same noise (the deviations equal
    to the hosts' documented 1e-6 relative)."""
    base = load_scenario("paper-ellipse").with_overrides(sensors="autoware-sample", plant="linear", cases=(),
                                                         duration_s=20.0)
    none = run_case(base, "pd+dob")
    sumo = run_case(base.with_overrides(host="sumo"), "pd+dob")
    scale = np.max(np.abs(none.trace.lateral_deviation_m))
    np.testing.assert_allclose(sumo.trace.measured_lateral_deviation_m, none.trace.measured_lateral_deviation_m,
                               rtol=0, atol=1e-6 * scale)
    assert np.std(none.trace.measured_lateral_deviation_m - none.trace.lateral_deviation_m) > 0.005  # noise is there


def test_the_grip_limit_in_the_engine_both_ways():
    """90 km/h on the ellipse's tightest arc (R = 180 m, 3.47 m/s^2), steady start: CommonRoad's tyres hold it at
    mu = 0.8 and not at mu = 0.3; the linear tyres at mu = 0.3 keep following, and the run says so."""
    base = load_scenario("paper-ellipse").with_overrides(speed_kmh=90.0, mass_kg=2000.0, start="steady-state",
                                                         duration_s=20.0, cases=())
    holds = run_case(base.with_overrides(plant="commonroad-std", friction=0.8), "pd+pdob")
    assert holds.summary["stable"] and holds.summary["max_lateral_m"] < 0.1
    slides = run_case(base.with_overrides(plant="commonroad-std", friction=0.3), "pd+pdob")
    assert slides.summary["status"] == "unstable"
    linear = run_case(base.with_overrides(plant="linear", friction=0.3), "pd+pdob")
    assert linear.summary["stable"] and any("the linear tyres do not saturate" in w for w in linear.warnings)


def test_a_friction_zone_is_a_grip_limit_and_a_time_series(tmp_path):
    """An icy patch (mu = 0.2) on the ellipse's tightest arc at 90 km/h: CommonRoad's car slides there, the
    friction it drove on is recorded sample by sample."""
    from dobdrive.agent.road import FrictionZone

    zone = FrictionZone(2400.0, 2552.0, 0.2, "ice")  # the arc before the start (s = 0 is the tightest point)
    base = load_scenario("paper-ellipse").with_overrides(speed_kmh=90.0, mass_kg=2000.0, cases=(), duration_s=110.0,
                                                         friction_zones=(zone,), plant="commonroad-std")
    result = run_case(base, "pd+pdob")
    mu = result.trace.friction
    assert set(np.unique(mu)) <= {1.0, 0.2} and np.any(mu == 0.2)
    assert result.summary["status"] == "unstable" and result.summary["unstable_at_s"] > 90.0  # on the ice
    text = (tmp_path / "zone.toml")
    text.write_text('[path]\nkind = "ellipse"\n[[friction_zone]]\nstart_m = 100\nend_m = 50\nfriction = 0.3\n')
    done = dobdrive("run", "--scenario", str(text), "--no-progress")
    assert done.returncode == 2 and "friction_zone[0].end_m: must be > start_m = 100 m" in done.stderr


@pytest.mark.sumo
def test_the_commonroad_plant_in_sumo():
    base = load_scenario("paper-ellipse").with_overrides(plant="commonroad-std", host="sumo", speed_kmh=50.0,
                                                         mass_kg=1600.0, duration_s=10.0, cases=())
    result = run_case(base, "pd+dob")
    assert result.summary["stable"] and result.summary["plant"] == "commonroad-std"
    none = run_case(base.with_overrides(host="none"), "pd+dob")
    # SUMO measures against its lane polyline (1 m shape points, within 0.73 mm of the ellipse), the run without
    # SUMO against the ellipse sampled every 0.5 m: the nonlinear plants' documented 1% between the hosts
    assert result.rms_lateral_m == pytest.approx(none.rms_lateral_m, rel=0.01)


def test_realism_study_runs_and_refuses_bad_input():
    done = dobdrive("realism-study", "--controller", "pd", "pd+pdob", "--rungs", "ideal", "+ lag", "--json",
                    "--no-progress", check=True)
    rows = json.loads(done.stdout)
    assert len(rows) == 2 * 2 * 4
    pd_lag = [r for r in rows if r["controller"] == "pd" and r["rung"] == "+ lag"]
    assert all(r["status"] == "unstable" for r in pd_lag)
    assert all(r["stable"] for r in rows if r["controller"] == "pd+pdob")
    bad = dobdrive("realism-study", "--rungs", "+ rain", "--no-progress")
    assert bad.returncode == 2 and "rungs: unknown rung '+ rain'" in bad.stderr and "Traceback" not in bad.stderr


def test_the_recording_carries_the_commanded_and_actual_angle_and_the_friction(tmp_path):
    """A real .rrd read back: the actual front-wheel angle lags the commanded one (the actuator's lag), the
    measured deviation is the true one plus noise, and the friction zone is drawn and recorded."""
    from dobdrive.agent.road import FrictionZone
    from dobdrive.scenarios.output.recording import entity_paths, read_signal, run_label, write_recording

    scenario = load_scenario("paper-ellipse").with_overrides(actuator=["time_constant_s=0.05"], sensors="autoware-sample",
                                                             friction_zones=(FrictionZone(50.0, 150.0, 0.4, "wet"),),
                                                             duration_s=10.0, cases=())
    result = run_case(scenario, "pd+dob")
    assert result.summary["stable"]
    path = write_recording([result], tmp_path / "real.rrd")
    label = run_label(result.controller)
    _, command = read_signal(path, "command_rad", label)
    _, actual = read_signal(path, "front_wheel_angle_rad", label)
    _, mu = read_signal(path, "friction", label)
    np.testing.assert_array_equal(actual, result.trace.front_wheel_angle_rad)
    assert np.max(np.abs(actual - command)) > 1e-4  # the lag: the wheels are not where the command is
    assert set(np.unique(mu)) == {1.0, 0.4}
    assert "/world/friction_zones/wet" in entity_paths(path)
