"""Tier 2: the one engine without SUMO: your own controller, outcomes as results, plants, starts, hooks."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dobdrive.agent.errors import ScenarioError
from dobdrive.scenarios import load_scenario, run_case

REPO = Path(__file__).resolve().parents[2]
MY_PD = f"{REPO / 'scenarios' / 'examples' / 'my_pd.py'}:MyPD"


def _controller_file(tmp_path, body: str, name: str = "Probe") -> str:
    path = tmp_path / f"{name.lower()}.py"
    path.write_text(f"import math\n\nclass {name}:\n    def __init__(self, context, **options):\n"
                    f"        self.dt = context.sample_time_s\n        self.options = options\n"
                    f"    def reset(self):\n        self.k = 0\n    def step(self, m):\n        self.k += 1\n{body}")
    return f"{path}:{name}"


@pytest.mark.parametrize("scenario, overrides", [("paper-ellipse", {"speed_kmh": 90.0, "mass_kg": 3200.0, "cases": ()}),
                                                 ("paper-crosswind", {}),
                                                 ("paper-delay", {"actuator_delay_s": 0.1})])
def test_a_user_pd_reproduces_the_builtin_pd(scenario, overrides):
    """The issue's contract, exactly as written, implementing the paper's PD: equal to 1e-9 (here: to rounding)."""
    case = load_scenario(scenario).with_overrides(**overrides)
    builtin = run_case(case, "pd")
    mine = run_case(case, MY_PD)
    assert mine.controller == "MyPD" and mine.summary["controller"] == "MyPD"
    assert_allclose(mine.lateral_deviation_m, builtin.lateral_deviation_m, rtol=1e-9, atol=1e-12)
    assert mine.rms_lateral_m == pytest.approx(builtin.rms_lateral_m, rel=1e-9)


def test_options_reach_a_user_controller():
    case = load_scenario("paper-crosswind").with_overrides(controller_options=(("kp", 0.3),))
    mine = run_case(case, MY_PD)
    builtin = run_case(case.with_overrides(kp=0.3, controller_options=()), "pd")
    assert mine.rms_lateral_m == pytest.approx(builtin.rms_lateral_m, rel=1e-9)
    with pytest.raises(ScenarioError, match="controller.options"):
        case.with_overrides(controller_options=(("kp", [1, 2]),))


def test_a_controller_that_raises_ends_the_run_as_a_result(tmp_path):
    spec = _controller_file(tmp_path, "        if self.k > 150:\n            raise ValueError('my bug')\n"
                                      "        return -0.2 * m.lateral_deviation_m\n", "Boom")
    result = run_case(load_scenario("paper-crosswind"), spec)
    s = result.summary
    assert s["status"] == "controller error" and s["stable"] is None and s["rms_lateral_m"] is None
    assert s["event"] == "controller Boom raised at t = 1.50 s: ValueError: my bug"
    assert "boom.py" in s["error_traceback"] and "ValueError: my bug" in s["error_traceback"]
    assert result.trace.steps == 150


@pytest.mark.parametrize("body, text", [("        return math.nan if self.k > 20 else 0.0\n", "non-finite steering command (nan)"),
                                        ("        return 'left'\n", "returned str 'left' at t = 0.00 s, not a number"),
                                        ("        return None\n", "returned NoneType None"),
                                        ("        return math.inf\n", "non-finite")])
def test_a_controller_that_returns_nonsense_ends_the_run(tmp_path, body, text):
    result = run_case(load_scenario("paper-ellipse").with_overrides(cases=()), _controller_file(tmp_path, body))
    assert result.summary["status"] == "controller error" and text in result.summary["event"]


def test_numpy_and_integer_commands_are_numbers(tmp_path):
    spec = _controller_file(tmp_path, "        import numpy\n        return numpy.float64(0.0) if self.k % 2 else 0\n")
    assert run_case(load_scenario("paper-ellipse").with_overrides(cases=(), duration_s=1.0), spec).summary["status"] == "ok"


def test_an_interrupt_is_not_instability(tmp_path):
    spec = _controller_file(tmp_path, "        if self.k > 200:\n            raise KeyboardInterrupt\n        return 0.0\n")
    result = run_case(load_scenario("paper-ellipse").with_overrides(cases=()), spec)
    s = result.summary
    assert s["status"] == "interrupted" and s["stable"] is None and s["interrupted"] is True
    assert s["event"] == "interrupted at t = 2.00 s" and s["unstable_at_s"] is None
    assert s["steps"] == 200 and s["rms_lateral_m"] == pytest.approx(np.sqrt(np.mean(result.lateral_deviation_m ** 2)))


def test_unstable_is_a_result_with_its_time():
    result = run_case(load_scenario("paper-ellipse").with_overrides(cases=(), params="table1", speed_kmh=90.0), "pd")
    s = result.summary
    assert s["status"] == "unstable" and s["stable"] is False and 0 < s["unstable_at_s"] < 60
    assert s["event"] == f"unstable at t = {s['unstable_at_s']:.2f} s" and s["rms_lateral_m"] is None
    assert np.all(np.isfinite(result.lateral_deviation_m))


def test_the_nonlinear_plant_runs_without_sumo_and_agrees_with_the_linear_one():
    case = load_scenario("paper-crosswind")
    linear = run_case(case, "pd+dob")
    nonlinear = run_case(case.with_overrides(plant="nonlinear"), "pd+dob")
    assert nonlinear.summary["plant"] == "nonlinear" and nonlinear.summary["host"] == "none"
    assert nonlinear.rms_lateral_m == pytest.approx(linear.rms_lateral_m, rel=0.005)


def test_an_open_road_ends_the_run_with_a_note():
    """Every host ends an open road's run 10 m before its end (SUMO needs route ahead of the front bumper):
    at 60 km/h on a 100 m road, after 90 m = 5.40 s."""
    case = load_scenario("paper-ellipse").with_overrides(path_kind="straight", straight_length_m=100.0, cases=())
    result = run_case(case, "pd+dob")
    s = result.summary
    assert s["status"] == "ok" and s["stable"] is True and s["steps"] < case.steps
    assert s["note"] == "the road ended at t = 5.40 s (s = 90.0 m)"


def test_sensor_delay_from_rest_and_from_steady_state():
    for start in ("rest", "steady-state"):
        case = load_scenario("paper-delay").with_overrides(start=start, actuator_delay_s=0.0, sensor_delay_s=0.05)
        result = run_case(case, "pd")
        assert result.summary["status"] == "ok", result.summary


def test_the_step_loop_calls_neither_control_nor_scipy():
    from dobdrive.agent.engine import run
    from dobdrive.scenarios.api import build_case

    built = build_case(load_scenario("paper-crosswind").with_overrides(duration_s=2.0), "pd+dob")
    called = set()

    def profiler(frame, event, arg):
        if event in ("call", "c_call"):
            module = frame.f_globals.get("__name__", "") if event == "call" else getattr(arg, "__module__", "") or ""
            called.add(module.split(".")[0])

    built.case.plant.cells(built.case.speed_mps)  # the one speed cell, computed before the loop
    sys.setprofile(profiler)
    try:
        trace, outcome, _ = run(built.case)
    finally:
        sys.setprofile(None)
    assert trace.steps == 200 and outcome.status == "ok"
    assert "control" not in called and "scipy" not in called, called
    assert {"agent"} <= called


@pytest.mark.parametrize("controller", ["stanley", "lqr", "pd+smith"])
@pytest.mark.parametrize("corner", ["a", "b", "c", "d"])
def test_the_baselines_are_stable_at_the_four_corners(controller, corner):
    """With their defaults (the Smith predictor told the delay, here none)."""
    base = load_scenario("paper-ellipse")
    point = next(c for c in base.cases if c.name == corner)
    case = base.with_overrides(speed_kmh=point.speed_kmh, mass_kg=point.mass_kg, cases=())
    if controller == "pd+smith":
        case = case.with_overrides(controller_options=(("delay_s", 0.0),))
    result = run_case(case, controller)
    assert result.summary["status"] == "ok", result.summary["event"]
    assert result.summary["max_lateral_m"] < 1.0


def test_lqr_feedforward_and_stanley_kinematics():
    """LQR with curvature feed-forward has no steady offset at the nominal point; Stanley without it needs one."""
    case = load_scenario("paper-ellipse").with_overrides(cases=(), path_kind="ellipse")
    lqr = run_case(case, "lqr")
    stanley = run_case(case, "stanley")
    assert lqr.rms_lateral_m < 0.005 < stanley.rms_lateral_m
    assert math.isfinite(lqr.trace.observer_estimate[-1])  # its side-slip estimate is recorded


@pytest.mark.parametrize("body, raised", [("        import sys\n        sys.exit(0)\n", "SystemExit: 0"),
                                          ("        raise SystemExit('bye')\n", "SystemExit: bye")])
def test_a_controller_that_exits_is_a_controller_error(tmp_path, body, raised):
    """Issue 23: ``sys.exit(0)`` in ``step()`` ended dobdrive with status 0 and no output."""
    spec = _controller_file(tmp_path, "        if self.k > 50:\n" + body.replace("        ", "            ") +
                            "        return 0.0\n", "Quitter")
    result = run_case(load_scenario("paper-ellipse").with_overrides(cases=(), duration_s=2.0), spec)
    s = result.summary
    assert s["status"] == "controller error" and s["event"] == f"controller Quitter raised at t = 0.50 s: {raised}"
    assert result.trace.steps == 50


def test_on_the_command_line_an_exiting_controller_fails_and_a_printing_one_keeps_json_clean(tmp_path):
    from conftest import run_dobdrive

    quitter = _controller_file(tmp_path, "        if self.k > 50:\n            import sys\n            sys.exit(0)\n"
                                         "        return 0.0\n", "Quitter")
    out = run_dobdrive("run", "--host", "none", "--duration-s", "2", "--controller", quitter, "--no-progress")
    assert out.returncode == 1 and "controller Quitter raised at t = 0.50 s: SystemExit: 0" in out.stderr
    assert "Quitter" in out.stdout  # the run's line is printed
    talker = _controller_file(tmp_path, "        print('step', self.k)\n        return -0.2 * m.lateral_deviation_m\n",
                              "Talker")
    for command in (("run", "--duration-s", "1"), ("table2", "--duration-s", "1")):
        out = run_dobdrive(*command, "--host", "none", "--controller", talker, "--json", "--no-progress")
        assert out.returncode == 0, out.stderr
        json.loads(out.stdout)  # nothing but the JSON on stdout
        assert "step 100" in out.stderr
    build_exit = _controller_file(tmp_path, "        return 0.0\n", "Builder").replace(":Builder", ":Builder")
    path = Path(build_exit.rpartition(":")[0])
    path.write_text(path.read_text().replace("        self.dt = context.sample_time_s\n",
                                             "        raise SystemExit(3)\n"))
    out = run_dobdrive("run", "--host", "none", "--duration-s", "1", "--controller", build_exit)
    assert out.returncode == 2 and "controller Builder could not be built: SystemExit: 3" in out.stderr


def test_the_summary_is_computed_online_and_exactly_whatever_the_trace_keeps():
    """Issue 23: a run of a day cannot keep its trace; its summary is accumulated as the samples come, and gives
    the very bits of the all-in-memory computation: an exactly rounded sum of the squares (math.fsum here, from
    the standard library, over the whole trace at once; the engine adds integer-exact blocks)."""
    scenario = load_scenario("paper-crosswind").with_overrides(duration_s=200.0, cases=())
    everything = run_case(scenario, "pd+dob", trace_tail=None)
    assert everything.trace.first == 0 and everything.trace.kept == everything.trace.steps == 20_000
    y = everything.lateral_deviation_m
    zone = everything.trace.wind_force_n != 0.0
    s = everything.summary
    assert s["rms_lateral_m"] == math.sqrt(math.fsum((y * y).tolist()) / y.size)
    assert s["zone_rms_lateral_m"] == math.sqrt(math.fsum((y[zone] ** 2).tolist()) / np.count_nonzero(zone))
    assert s["max_lateral_m"] == np.max(np.abs(y)) and s["zone_samples"] == np.count_nonzero(zone) > 0
    for tail in (1000, 1):
        bounded = run_case(scenario, "pd+dob", trace_tail=tail)
        for key in ("rms_lateral_m", "max_lateral_m", "zone_rms_lateral_m", "zone_max_lateral_m", "zone_samples",
                    "steps", "status"):
            assert bounded.summary[key] == s[key], (tail, key)
        trace = bounded.trace
        assert trace.first == 20_000 - tail and trace.kept == tail and trace.steps == 20_000
        assert_allclose(bounded.time_s, everything.time_s[-tail:], rtol=0, atol=0)
        for name in trace.CHANNELS:
            np.testing.assert_array_equal(getattr(trace, name), getattr(everything.trace, name)[-tail:])
    # the old in-memory formula (pairwise summation) agrees to its own rounding: a relative error below
    # log2(n) eps ~ 1.6e-15 for 20,000 positive terms, halved by the square root
    assert s["rms_lateral_m"] == pytest.approx(float(np.sqrt(np.mean(y * y))), rel=1e-14)


def test_the_fast_step_hook_is_used_only_where_it_is_the_same_step():
    """Issue 27: the engine calls ``step_deviation(y, r)`` instead of ``step(m)`` (no Measurement per sample)
    only when the class whose ``step`` runs defines the hook too; it gives the same command as ``step``."""
    from dobdrive.agent.controllers.contract import Measurement, deviation_step
    from dobdrive.agent.controllers.paper import PD, PDCDOB, PDDOB
    from dobdrive.agent.engine import run
    from dobdrive.scenarios.api import build_case

    class Zero(PD):  # a user's subclass that overrides step alone keeps its own step
        def step(self, m):
            return 0.0

    context = build_case(load_scenario("paper-ellipse"), "pd").case.context
    assert deviation_step(Zero(context)) is None and deviation_step(object()) is None
    for cls in (PD, PDDOB, PDCDOB):
        fast, plain = cls(context), cls(context)
        assert deviation_step(fast) is not None
        for k in range(200):
            y, r = 0.05 * math.sin(0.03 * k), (0.01 if k > 100 else 0.0)
            assert fast.step_deviation(y, r) == plain.step(Measurement(k * 0.01, y, 0.0, 0.0, 0.0, 20.0, r))
    case = build_case(load_scenario("paper-ellipse").with_overrides(duration_s=2.0), "pd").case
    case.controller = Zero(case.context)
    trace, outcome, _ = run(case)
    assert outcome.status == "ok" and not np.any(trace.steering_rad)
