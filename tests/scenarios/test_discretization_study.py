"""Issue 16: which discretisation for a discrete DOB, answered by ``dobdrive discretization-study``.

The study's verdicts come from the closed loop's eigenvalues.  They are checked
here against a closed loop built independently (the textbook single-track
model discretised by python-control, the DOB's transfer functions composed
with python-control), against the engine's own runs (a loop the eigenvalues
call unstable diverges; one they call stable does not), and the command's
output and bad input are checked end to end.
"""

from __future__ import annotations

import json
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg
from conftest import run_dobdrive, textbook_single_track_zoh

from dobdrive.agent.discretize import discretize_tf
from dobdrive.agent.errors import InputError
from dobdrive.agent.model import PUBLISHED_GN_DEN_S, PUBLISHED_GN_NUM_S
from dobdrive.agent.params import EQ21
from dobdrive.scenarios.studies import discretization as study
from dobdrive.scenarios.config import load_scenario

CONTROL_METHOD = {"zoh": "zoh", "tustin": "tustin", "backward": "backward_diff"}
Q_DOB_DEN = (0.25, 1.0, 1.0)  # eq. (22)
EPS = np.finfo(float).eps


def _c2d(num, den, dt, method):
    """A filter discretised independently: python-control's c2d, or for Al-Alaoui the substitution (tested
    against a direct evaluation in tests/agent/test_discretize_filters.py)."""
    if method == "al-alaoui":
        tf = discretize_tf(num, den, dt, method)
        return control.tf(list(tf.num), list(tf.den), dt)
    return control.c2d(control.tf(list(num), list(den)), dt, CONTROL_METHOD[method])


def _independent_radius(speed_kmh, mass_kg, dt, method, kp=0.2, kd_s=0.0007):
    """Spectral radius of the PD+DOB loop built without dobdrive: plant from the textbook model, controller
    K = -(C + Q/G_n) / (1 - Q) with C(z) = kp + kd (1 - 1/z) / Ts, closed by u = K y."""
    p = EQ21
    ad, bd = textbook_single_track_zoh(speed_kmh / 3.6, mass_kg, p.cornering_stiffness_front_npr,
                                       p.cornering_stiffness_rear_npr, p.cg_to_front_axle_m, p.cg_to_rear_axle_m,
                                       p.yaw_inertia_kgm2, p.preview_distance_m, dt)
    plant = control.ss(ad, bd[:, :1], np.array([[0.0, 0.0, 0.0, 1.0]]), np.zeros((1, 1)), dt)
    q = _c2d((1.0,), Q_DOB_DEN, dt, method)
    gn = _c2d(PUBLISHED_GN_NUM_S, PUBLISHED_GN_DEN_S, dt, method)
    pd = control.tf([kp + kd_s / dt, -kd_s / dt], [1.0, 0.0], dt)
    controller = control.minreal(-(pd + control.minreal(q / gn, verbose=False)) / (1 - q), verbose=False)
    return _dominant(np.asarray(control.feedback(plant, control.ss(controller), sign=1).A))


def _dominant(loop):
    """(|dominant eigenvalue|, its error bound): the eigenvalue's condition number times the rounding of the
    matrix (for the reference's polynomial realisation of an 8th-order controller the condition is up to ~1e8)."""
    values, left, right = scipy.linalg.eig(loop, left=True, right=True)
    dominant = int(np.argmax(np.abs(values)))
    left_vector, right_vector = left[:, dominant], right[:, dominant]
    condition = np.linalg.norm(left_vector) * np.linalg.norm(right_vector) / abs(left_vector.conj() @ right_vector)
    return float(abs(values[dominant])), float(condition * EPS * np.linalg.norm(loop))


@pytest.fixture(scope="module")
def corners():
    base = load_scenario("paper-ellipse")
    return dict(zip(base.case_names(), base.case_scenarios()))


@pytest.mark.parametrize("method, sample_time_s, corner", [
    ("zoh", 0.01, "d"), ("tustin", 0.05, "c"), ("backward", 0.1, "c"), ("al-alaoui", 0.07, "d"), ("zoh", 0.02, "b"), ("zoh", 0.1, "c"),
])
def test_loop_radius_matches_an_independent_closed_loop(corners, method, sample_time_s, corner):
    """The loop the study judges equals one composed with python-control from the textbook plant (from 10 ms up:
    below, the reference's polynomial realisation is too ill-conditioned to resolve the radius), to the
    accuracy the two loops' conditioning allows (each dominant eigenvalue's condition number times the
    rounding of its matrix)."""
    scenario = study._pd_at(corners[corner], sample_time_s, method)
    case = study._build(scenario, "pd+dob")
    ours = study.loop_radius(case, scenario.speed_mps)
    ours_again, our_error = _dominant(study.loop_matrix(case, scenario.speed_mps))
    reference, reference_error = _independent_radius(scenario.speed_kmh, scenario.mass_kg, sample_time_s, method)
    assert ours == pytest.approx(ours_again, abs=our_error)
    assert reference_error + our_error < 1e-5  # still sharp enough to tell a stable loop from one 1e-5 outside
    # Beyond the eigenvalue bounds, the two loops' coefficients differ: ours and c2d's are rounded differently,
    # and where Tustin, backward and Al-Alaoui cancel the factors Q and G_n share, both sides drop roots found
    # to ~sqrt(eps) only (a double root).  What the radius is for is the verdict, which has a margin of 1e-6:
    # agreement to 1% of it (1e-8) means the same verdict, and a wrong realisation moves the radius by far more.
    assert abs(ours - reference) <= max(10 * (reference_error + our_error), study.MARGIN / 100)


def test_the_pd_keeps_its_continuous_derivative_across_the_sweep(corners):
    """At the scenario's Ts the backward-ts PD of the sweep is the scenario's backward PD, sample for sample."""
    from dobdrive.scenarios.api import run_case

    base = corners["d"]
    same = study._pd_at(base, base.sample_time_s, "zoh")
    assert same.pd_form == "backward-ts" and same.kd == pytest.approx(base.kd * base.sample_time_s, rel=1e-15)
    a, b = run_case(base, "pd+dob"), run_case(same, "pd+dob")
    np.testing.assert_allclose(b.trace.lateral_deviation_m, a.trace.lateral_deviation_m, rtol=1e-9, atol=1e-13)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    png = tmp_path_factory.mktemp("dstudy") / "study.png"
    done = run_dobdrive("discretization-study", "--sample-times-ms", "10", "50", "100", "--json", "--plot", str(png),
                        "--no-progress", check=True)
    return json.loads(done.stdout), png


def test_the_study_prints_table2_per_method_and_the_sweep(report):
    data, png = report
    assert data["methods"] == ["zoh", "tustin", "backward", "al-alaoui"]
    assert [row["corner"] for row in data["table"]] == ["a", "b", "c", "d", "crosswind"] * 4
    assert len(data["sweep"]) == 4 * 3
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    # the ZOH rows are the paper's Table II reproduction (`dobdrive table2`), run for run
    table2 = json.loads(run_dobdrive("table2", "--host", "none", "--json", "--no-progress", check=True).stdout)
    for row in table2:
        mine = next(r for r in data["table"] if r["method"] == "zoh" and r["corner"] == row["corner"])
        assert mine["pd_rms_m"] == pytest.approx(row["controllers"]["pd"]["rms_lateral_m"], rel=1e-12)
        assert mine["dob_rms_m"] == pytest.approx(row["controllers"]["pd+dob"]["rms_lateral_m"], rel=1e-12)
    assert any("Ref. [16]'s ranking" in line for line in data["findings"])


def test_the_verdicts_agree_with_the_runs(report):
    """Where the eigenvalues say stable the 60 s runs stay bounded; where a mode grows by 1000x or more within
    the run, the run is reported unstable (never a NaN)."""
    data, _ = report
    for row in data["sweep"]:
        for corner, radius in row["radius"].items():
            samples = 60.0 / row["sample_time_s"]
            status, rms = row["dob_status"][corner], row["dob_rms_m"][corner]
            if radius < 1.0:
                assert rms is not None and np.isfinite(rms) and rms < 1.0, (row["method"], row["sample_time_s"], corner)
            elif radius ** samples > 1e3:
                assert rms is None and status == "unstable", (row["method"], row["sample_time_s"], corner, status)
                assert 0 < row["dob_unstable_at_s"][corner] <= 60.0


def test_the_limits_are_bisected_inside_their_brackets(report):
    data, _ = report
    for method, limit in data["limits"].items():
        low, high = limit["bracket_s"]
        assert low <= limit["limit_s"] < high
        scenario = load_scenario("paper-ellipse")
        corners = list(zip(scenario.case_names(), scenario.case_scenarios()))
        assert study._stable_everywhere(corners, method, limit["limit_s"], "pd+dob")
        step = (high - low) / 2 ** study.BISECTIONS
        assert not study._stable_everywhere(corners, method, limit["limit_s"] + 2 * step, "pd+dob")


def test_tustin_needs_the_common_factors_cancelled(report):
    """Tustin gives Q and G_n the same double zero at z = -1: the plain quotient Q/G_n has a double pole on the
    unit circle there (unstable: one Jordan block, an impulse response growing like k; issue 23 found the word
    "marginal" for it wrong); the observer's cancels them and is stable."""
    data, _ = report
    for row in data["sweep"]:
        if row["method"] == "tustin":
            assert row["uncancelled_verdict"] == "unstable" and row["q_over_gn_stable"]
            assert abs(row["uncancelled_max_pole"] - 1.0) < 1e-4  # on the circle, not outside it
            assert row["uncancelled_order"] == row["q_over_gn_order"] + 2
        else:
            assert row["uncancelled_verdict"] == "stable"


def test_a_filter_that_cannot_be_built_is_a_result(monkeypatch):
    """A Q/G_n that cannot be realised (here: a refusal injected into the build) becomes the row's note, and
    the study goes on."""
    real_build = study._build

    def build(scenario, controller):
        if scenario.discretization == "backward" and scenario.sample_time_s > 0.04:
            raise InputError("discretization: Q/G_n improper with backward at 50 ms")
        return real_build(scenario, controller)

    monkeypatch.setattr(study, "_build", build)
    base = load_scenario("paper-ellipse")
    out = study.run_study(base, None, methods=("backward",), sample_times_s=(0.01, 0.05), simulate=False)
    broken = next(r for r in out["sweep"] if r["sample_time_s"] == 0.05)
    assert broken["verdict"] == "cannot be built" and "Q/G_n improper with backward at 50 ms" in broken["note"]
    assert out["limits"]["backward"]["largest_stable_grid_s"] == 0.01
    assert any("Q/G_n improper" in line for line in out["findings"])


@pytest.mark.parametrize("args, message", [
    (("--methods", "euler"), "methods: unknown discretisation 'euler' (allowed: zoh, tustin, backward, al-alaoui)"),
    (("--sample-times-ms", "200"), "sample_time_s: must be in [0.0001, 0.1] s"),
    (("--sample-times-ms", "0"), "sample_time_s: must be in [0.0001, 0.1] s"),
    (("--plot", "study.jpg"), "plot: 'study.jpg' must end in .png"),
    (("--scenario", "paper-crosswind"), "has no [[cases]]"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    done = run_dobdrive("discretization-study", *args, "--no-progress", cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_every_command_takes_the_discretization_and_refuses_an_unknown_one(tmp_path):
    """`run`, `table2`, `delay-study`, `sweep` and `discretize` take --discretization; an unknown method is
    exit 2 naming the allowed ones."""
    for command in (["run"], ["table2"], ["delay-study"], ["sweep", "--grid", "speed_kmh=50:90:2"], ["discretize"]):
        done = run_dobdrive(*command, "--discretization", "euler", "--no-progress", cwd=tmp_path)
        assert done.returncode == 2 and "Traceback" not in done.stderr, (command, done.stderr)
        assert "zoh" in done.stderr and "al-alaoui" in done.stderr, (command, done.stderr)
        assert len(done.stderr.strip().splitlines()) == 1, (command, done.stderr)
    zoh = json.loads(run_dobdrive("discretize", "--json", check=True).stdout)
    tustin = json.loads(run_dobdrive("discretize", "--discretization", "tustin", "--json", check=True).stdout)
    assert tustin.keys() == zoh.keys() and tustin["discretization"] == "tustin"
    run = json.loads(run_dobdrive("delay-study", "--discretization", "tustin", "--delays", "0", "--corners", "nominal",
                                  "--controller", "pd+cdob", "--json", "--no-progress", check=True).stdout)
    assert run and all(r.get("status", "ok") for r in run)


def test_the_published_cdob_is_unstable_a_jordan_block_at_z_one(report, corners):
    """Issue 23: the study called the CDOB loop "marginally stable" and "not unstable up to 100 ms" while its own
    radii exceeded 1 + 1e-6 at 1-2 ms. Its double pole at z = 1 has one eigenvector: a Jordan block, unstable.
    Checked three ways: the study's verdicts (and that they agree with its radii), the null spaces of A - I and
    (A - I)^2 by scipy, and the growth of y when the real controller and plant objects are stepped."""
    data, _ = report
    for row in data["sweep"]:
        for controller, key in (("pd+cdob", "cdob_radius"), ("pd+dob", "radius")):
            for corner, radius in row[key].items():
                if radius > 1.0 + study.MARGIN:
                    assert row["verdicts"][controller][corner] == "unstable", (controller, row["method"], corner)
        assert set(row["verdicts"]["pd+cdob"].values()) == {"unstable"}
        assert all(tuple(j) == (2, 1) for j in row["cdob_jordan"].values())
    assert all(limit["limit_s"] is None and limit["largest_stable_grid_s"] is None
               for limit in data["cdob_limits"].values())
    text = " ".join(data["findings"])
    assert "CDOB loop (Q_CDOB of 50 rad/s) is unstable at every Ts" in text and "Jordan block" in text
    assert "not unstable" not in text and "marginally stable wherever" not in text
    growth = data["cdob_growth"]
    assert growth["dy_dt_mps"] == pytest.approx(growth["v_dpsi_mps"], rel=1e-9) and abs(growth["v_dpsi_mps"]) > 0
    # eigenvectors at z = 1 (scipy's null spaces; the singular values of A - I jump from ~1e-17 to >= 1e-3, so
    # any rcond between separates them)
    scenario = study._pd_at(corners["c"], 0.01, "zoh")
    loop = study.loop_matrix(study._build(scenario, "pd+cdob"), scenario.speed_mps)
    shifted = loop - np.eye(len(loop))
    assert scipy.linalg.null_space(shifted, rcond=1e-9).shape[1] == 1
    assert scipy.linalg.null_space(shifted @ shifted, rcond=1e-9).shape[1] == 2
    eigenvector = scipy.linalg.null_space(shifted, rcond=1e-9)[:, 0]
    assert np.max(np.abs(eigenvector[:3])) < 1e-9 * abs(eigenvector[3])  # a pure lateral offset: never fed back
    # the growth: the real pd+cdob and plant objects on a straight road from a 1 mrad heading error (zero delay)
    from dobdrive.agent.controllers.contract import Measurement
    from dobdrive.scenarios.api import build_case

    road = load_scenario("paper-ellipse").with_overrides(path_kind="straight", straight_length_m=1e5, cases=())
    for name in ("pd", "pd+cdob"):
        case = build_case(road, name).case
        plant, controller, host = case.plant, case.controller, case.host
        controller.reset()
        plant.start_at((0.0, 0.0, 1e-3, 0.0), 0.0, *host.placement())
        host.open(plant)
        speed, ys, headings = road.speed_mps, [], []
        for k in range(6000):
            s, e, dpsi, y, wind, _ = host.measure(plant, k * 0.01)
            plant.step(controller.step(Measurement(k * 0.01, y, e, dpsi, s, speed, 0.0)), wind, speed, speed)
            ys.append(y)
            headings.append(dpsi)
        slope = np.polyfit(np.arange(2000, 6000) * 0.01, ys[2000:], 1)[0]
        if name == "pd":  # the PD alone corrects the heading and the offset
            assert abs(headings[-1]) < 1e-12 and abs(ys[-1]) < 1e-12
        else:  # the CDOB holds the heading error, and y grows at V times it: without bound
            assert headings[-1] == pytest.approx(1e-3, rel=1e-6) and headings[2000] == pytest.approx(1e-3, rel=1e-6)
            assert slope == pytest.approx(speed * headings[-1], rel=1e-6) and ys[-1] > 0.9


def test_the_limits_read_the_same_in_the_table_and_in_the_findings(report):
    """Issue 23: the Tustin limit was 69.95 ms in the table, 69.9 in the findings (and 70.0 in the README)."""
    data, _ = report
    table = study.format_report(data)
    findings = " ".join(data["findings"])
    for method, limit in data["limits"].items():
        text = f"{1e3 * limit['limit_s']:.2f} ms"
        assert f"{method} {text}" in findings and text in table, (method, text)
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    assert "| largest Ts, DOB loop stable at all corners | 78.20 ms | 69.95 ms | 63.06 ms | 61.34 ms |" in readme
