"""``dobdrive bench``: every figure comes out, beside its bound and the machine load (no timing is asserted:
speed is measured by the benchmark, never by a timed test)."""

import json

import pytest
from conftest import run_dobdrive as dobdrive

from dobdrive.scenarios.cli.bench import BOUNDS


@pytest.mark.sumo
def test_bench_json_gives_every_figure_with_its_bound_and_the_load():
    done = dobdrive("bench", "--quick", "--repeat", "1", "--only", "startup", "loop", "hosted", "stream", "soak", "--json",
                    "--no-progress", check=True)
    report = json.loads(done.stdout)
    assert report["errors"] == {}
    assert len(report["load_before"]) == 3 and len(report["load_after"]) == 3
    assert report["machine"]["cpus"] >= 1 and report["machine"]["numpy"]
    parts = report["parts"]
    assert set(parts) == {"startup", "loop", "hosted", "stream", "soak"}
    soak = parts["soak"]  # issue 23: peak memory of long runs against a minute's, and their summaries
    for host in ("none", "sumo"):
        assert soak[f"{host}_duration_s"] > soak["base_s"] and soak[f"{host}_base_mb"] > 0 and soak[f"{host}_long_mb"] > 0
        assert soak[f"{host}_rss_ratio"] == pytest.approx(soak[f"{host}_long_mb"] / soak[f"{host}_base_mb"])
        assert soak[f"{host}_same_summary"] is True and soak[f"{host}_summary"]["status"] == "ok"
    startup, hosted = parts["startup"], parts["hosted"]
    assert 0 < startup["help_s"] and 0 < startup["imports_s"] < startup["run_s"]
    assert startup["run_ratio"] == pytest.approx(startup["run_s"] / startup["imports_s"])
    assert hosted["vehicles"] == 20 and hosted["steps"] == 1000
    assert hosted["bare_step_us"] > 0 and hosted["hosted_step_us"] > 0 and 0 <= hosted["python_share"] <= 1
    assert parts["loop"]["engine_steps_per_s"] > 0 and parts["loop"]["batch_case_steps_per_s"] > 0
    assert parts["loop"]["floor_step_us"] > 0 and parts["loop"]["engine_floor_ratio"] > 0
    stream = parts["stream"]
    assert stream["streamed_cpu_s"] > 0 and stream["none_streamed_cpu_s"] > 0
    assert stream["streamed_wall_s"] > 0 and stream["wall_ratio"] > 0
    checks = {c["figure"]: c for c in report["checks"]}
    expected = {"startup.run_ratio", "startup.help_ratio", "hosted.ratio", "hosted.python_share", "stream.ratio",
                "soak.none_rss_ratio", "soak.sumo_rss_ratio", "loop.engine_floor_ratio"}
    assert set(checks) == expected
    for name, check in checks.items():
        assert check["bound"] == BOUNDS[name][0]
        assert check["ok"] == (check["value"] <= check["bound"])
    # issue 23: the text report of these very figures (`bench --quick` crashed there: KeyError 'streamed_s')
    from dobdrive.scenarios.cli.bench import _text

    text = _text(report)
    for start in ("startup  run", "loop     engine", "hosted   ", "stream   SUMO-hosted", "soak     paper-ellipse"):
        assert any(line.startswith(start) for line in text.splitlines()), (start, text)
    assert all(check["figure"] in text for check in report["checks"])


def test_bench_text_and_bad_input():
    done = dobdrive("bench", "--quick", "--repeat", "1", "--only", "loop", "--no-progress", check=True)
    assert "engine" in done.stdout and "k steps/s" in done.stdout and "load" in done.stdout
    for args, message in ((["--only", "warp"], "invalid choice"), (["--repeat", "0"], "repeat")):
        bad = dobdrive("bench", *args)
        assert bad.returncode == 2 and message in bad.stderr and "Traceback" not in bad.stderr


def test_the_plain_float_floor_does_the_engines_work():
    """Issue 27: the bench's floor is the same per-step work as the engine's step, not a similar one: on
    paper-ellipse under pd+dob both loops give the same samples (to 1e-12)."""
    import numpy as np

    from dobdrive.agent.engine import run
    from dobdrive.scenarios.api import build_case
    from dobdrive.scenarios.cli.bench_floor import floor_inputs, plain_float_loop
    from dobdrive.scenarios.config import load_scenario

    case = build_case(load_scenario("paper-ellipse"), "pd+dob").case
    inputs = floor_inputs(case)
    trace, outcome, _ = run(case)
    channels, wall = plain_float_loop(inputs, case.steps)
    assert outcome.status == "ok" and wall > 0
    for name, channel in (("y", "lateral_deviation_m"), ("e", "lateral_offset_m"), ("dpsi", "heading_error_rad"),
                          ("s", "arc_length_m"), ("u", "steering_rad"), ("estimate", "observer_estimate"),
                          ("yaw_rate", "yaw_rate_rps")):
        engine = getattr(trace, channel)
        assert len(channels[name]) == len(engine) == case.steps
        np.testing.assert_allclose(channels[name], engine, rtol=1e-12, atol=1e-12 * np.max(np.abs(engine)))
    assert np.max(np.abs(trace.lateral_deviation_m)) > 0.01  # a run that moved (the comparison means something)
