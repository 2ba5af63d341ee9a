"""The dobdrive command line, run as a user runs it (subprocess of the installed script)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import run_dobdrive as dobdrive

REPO = Path(__file__).resolve().parents[2]
MY_PD = f"{REPO / 'scenarios' / 'examples' / 'my_pd.py'}:MyPD"


def test_run_json_has_the_summary():
    out = dobdrive("run", "--scenario", "paper-ellipse", "--controller", "pd+dob", "--speed-kmh", "90",
                   "--mass-kg", "3200", "--json", check=True)
    summary = json.loads(out.stdout)
    for key in ("status", "stable", "rms_lateral_m", "max_lateral_m", "steps", "wall_s", "event", "note"):
        assert key in summary
    assert summary["stable"] is True and summary["status"] == "ok" and summary["steps"] == 6000
    assert summary["speed_kmh"] == 90 and summary["mass_kg"] == 3200


def test_run_unstable_is_a_result():
    out = dobdrive("run", "--params", "table1", "--speed-kmh", "90", "--controller", "pd", "--json", check=True)
    summary = json.loads(out.stdout)
    assert summary["stable"] is False and summary["unstable_at_s"] > 0 and summary["rms_lateral_m"] is None
    text = dobdrive("run", "--params", "table1", "--speed-kmh", "90", "--controller", "pd", check=True)
    assert "unstable at t = " in text.stdout and "nan" not in text.stdout.lower()
    assert "warning: params table1 oversteers: 90 km/h is above its critical speed 53.9 km/h" in text.stderr


def test_text_output_uses_significant_digits():
    text = dobdrive("run", "--scenario", "paper-ellipse", "--controller", "pd+pdob", "--delay-s", "0.3",
                    "--start", "steady-state", check=True).stdout
    assert "RMS 1.1" in text and "e-05 m" in text and "0.0000" not in text
    straight = dobdrive("run", "--scenario", "paper-ellipse", "--controller", "pd+dob", "--duration-s", "5",
                        check=True).stdout
    assert "RMS 0.0000" not in straight


def test_table2_several_controllers_and_json_rows():
    out = dobdrive("table2", "--host", "none", "--controller", "pd", "pd+dob", "stanley", "lqr", "--json",
                   "--no-progress", check=True)
    rows = json.loads(out.stdout)
    assert [(r["corner"], r["speed_kmh"], r["mass_kg"]) for r in rows] == [
        ("a", 50, 1600), ("b", 50, 3200), ("c", 90, 1600), ("d", 90, 3200)]
    for row in rows:
        assert set(row["controllers"]) == {"pd", "pd+dob", "stanley", "lqr"}
        for entry in row["controllers"].values():
            assert entry["status"] == "ok" and entry["rms_lateral_m"] > 0
        assert row["ratio"] <= 0.55 and row["paper_pd_rms_m"] > 0
    text = dobdrive("table2", "--host", "none", "--controller", "pd", "pd+dob", "stanley", "lqr", check=True)
    assert "stanley" in text.stdout and "lqr" in text.stdout and "paper PD" in text.stdout
    assert "table2" in text.stderr  # the progress bar, on stderr
    wind = json.loads(dobdrive("table2", "--host", "none", "--scenario", "paper-crosswind", "--controller", "pd",
                               "pd+dob", "lqr", "--json", check=True).stdout)
    assert len(wind) == 1 and wind[0]["controllers"]["lqr"]["zone_rms_lateral_m"] > 0


def test_discretize_json():
    out = json.loads(dobdrive("discretize", "--json", check=True).stdout)
    assert set(out) >= {"Gn_z", "Q_dob_z", "Q_cdob_z", "sample_time_s"}
    assert round(out["Gn_z"]["num"][0], 5) == 0.04867 and out["Gn_z"]["den"][0] == 1.0
    assert round(out["Q_cdob_z"]["num"][1], 5) == 0.06461
    tustin = json.loads(dobdrive("discretize", "--discretization", "tustin", "--json", check=True).stdout)
    assert set(tustin) == set(out) and tustin["discretization"] == "tustin" and tustin["Q_dob_z"] != out["Q_dob_z"]


def test_your_own_controller_on_the_command_line(tmp_path):
    mine = json.loads(dobdrive("run", "--controller", MY_PD, "--scenario", "paper-crosswind", "--json", check=True).stdout)
    builtin = json.loads(dobdrive("run", "--controller", "pd", "--scenario", "paper-crosswind", "--json", check=True).stdout)
    assert mine["controller"] == "MyPD" and mine["rms_lateral_m"] == pytest.approx(builtin["rms_lateral_m"], rel=1e-9)
    opt = json.loads(dobdrive("run", "--controller", MY_PD, "--controller-option", "kp=0.3", "--json", check=True).stdout)
    ref = json.loads(dobdrive("run", "--controller", "pd", "--kp", "0.3", "--json", check=True).stdout)
    assert opt["rms_lateral_m"] == pytest.approx(ref["rms_lateral_m"], rel=1e-9)
    boom = tmp_path / "boom.py"
    boom.write_text("class Boom:\n    def __init__(self, context):\n        self.k = 0\n    def reset(self):\n        self.k = 0\n"
                    "    def step(self, m):\n        self.k += 1\n        if self.k > 100:\n            raise RuntimeError('kaputt')\n"
                    "        return 0.0\n")
    record = tmp_path / "boom.rrd"
    done = dobdrive("run", "--controller", f"{boom}:Boom", "--rerun", str(record))
    assert done.returncode == 1
    assert "controller Boom raised at t = 1.00 s: RuntimeError: kaputt" in done.stderr and "boom.py" in done.stderr
    assert record.read_bytes()[:3] == b"RRF"  # the recording holds what was simulated
    assert sorted(p.name for p in tmp_path.iterdir()) == ["boom.py", "boom.rrd"]


def test_the_same_controller_twice_runs_once():
    done = dobdrive("run", "--controller", "pd", "pd", "--json", check=True)
    assert isinstance(json.loads(done.stdout), dict)
    assert "note: controller pd given twice; running it once" in done.stderr


def test_version_and_help_for_every_option():
    assert dobdrive("--version", check=True).stdout.startswith("dobdrive ")
    from dobdrive.scenarios.cli.main import _build_parser

    parser = _build_parser()
    missing = []

    def walk(p, where):
        for action in p._actions:
            if action.__class__.__name__ == "_SubParsersAction":
                for name, sub in action.choices.items():
                    walk(sub, f"{where} {name}")
            elif action.help in (None, "") and action.dest != "help":
                missing.append(f"{where} {action.option_strings or action.dest}")

    walk(parser, "dobdrive")
    assert not missing, missing


@pytest.mark.parametrize(
    "args, field",
    [
        (("run", "--speed-kmh", "0"), "speed_kmh"),
        (("run", "--speed-kmh", "-50"), "speed_kmh"),
        (("run", "--mass-kg", "0"), "mass_kg"),
        (("run", "--delay-s", "-0.1"), "actuator_delay_s"),
        (("run", "--delay-s", "0.015"), "actuator_delay_s"),
        (("run", "--controller", "lqg"), "controller: unknown controller 'lqg'"),
        (("run", "--controller", "missing_file.py:X"), "controller: no file"),
        (("run", "--scenario", "nope"), "scenario"),
        (("run", "--params", "table9"), "params: unknown parameter set 'table9'"),
        (("run", "--speed-kmh", "fast"), "speed_kmh"),
        (("run", "--wind-n", "100"), "wind_n"),
        (("run", "--duration-s", "0.004"), "duration_s: must be at least one sample"),
        (("run", "--duration-s", "0.004", "--rerun", "z.rrd"), "duration_s: must be at least one sample"),
        (("run", "--rerun", "z"), "rerun: 'z' must end in .rrd"),
        (("run", "--net-dir", "somewhere"), "net_dir: --net-dir is for the SUMO host"),
        (("run", "--controller-option", "kp"), "controller-option: expected KEY=VALUE"),
        (("run", "--controller-option", "zap=1"), "controller-option: 'zap' is not an option of pd+dob"),
        (("run", "--lane", "1"), "lane: only with --net and --route"),
        (("run", "--json", "--realtime", "0"), "realtime: must be in [0.01, 100]"),
        (("table2", "--duration-s", "0.004"), "duration_s: must be at least one sample"),
        (("table2", "--rerun", "/etc/hostname"), "rerun: '/etc/hostname' is a file; give a folder"),
        (("discretize", "--sample-time-s", "1e308"), "sample_time_s: must be in [0.0001, 0.1] s"),
        (("discretize", "--sample-time-s", "1e-300"), "sample_time_s: must be in [0.0001, 0.1] s"),
        (("discretize", "--sample-time-s", "100"), "sample_time_s: must be in [0.0001, 0.1] s"),
        (("discretize", "--discretization", "euler"), "--discretization"),
        (("design", "--sample-time-s", "10"), "sample_time_s: must be in [0.0001, 0.1] s"),
        (("design", "--frequencies", "100000000000"), "frequencies: must be [50, 200000]"),
        (("params", "show", "table9"), "params: unknown parameter set 'table9'"),
        (("frobnicate",), "COMMAND: invalid choice"),
        # issue 23: a ZeroDivisionError, and 1e-100 kg / friction that scored a perfect 0.0 m
        (("run", "--host", "none", "--speed-kmh", "1e-300"), "speed_kmh: must be in [1, 300] km/h (got 1e-300)"),
        (("run", "--host", "none", "--mass-kg", "1e-100"), "mass_kg: must be in [100, 100000] kg (got 1e-100)"),
        (("run", "--host", "none", "--friction", "1e-100"), "friction: must be in [0.05, 2] (got 1e-100)"),
        # issue 23: no abbreviated options (`--dur 5` ran 5 s, `--net-d` was --net-dir)
        (("run", "--host", "none", "--dur", "5"), "unrecognized arguments: --dur 5"),
        (("sweep", "--grid", "speed_kmh=50:90:2", "--work", "1"), "unrecognized arguments: --work 1"),
    ],
)
def test_bad_input_is_one_line_exit_2(args, field, tmp_path):
    out = dobdrive(*args, cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith("dobdrive: error:") and field in lines[0]
    assert "Traceback" not in out.stderr
    assert not list(tmp_path.iterdir())  # nothing written


@pytest.mark.parametrize("content, message", [
    (b"", "is empty"),
    (b'name = "x"\n[vehicle]\nspeed_kmh = 60\n', "has no [path] section"),
    (bytes(range(256)) * 4, "is not a text file"),
    (b'name = "x"\n[path]\nkind = "ellipse"\n[vehicle]\ncolour = "red"\n', "vehicle.colour: unknown key"),
    (b'[path]\nkind = "ellipse"\n[[cases]]\nspeed_kmh = -1\n', "cases[0].speed_kmh: must be in [1, 300] km/h (got -1)"),
    (b'[path]\nkind = "ellipse"\n[[crosswind]]\nstart_m = 900000\nend_m = 900100\nforce_n = 500\n',
     "crosswind[0] (zone0).start_m: 900000 m lies beyond the loop length"),
    (b'[path]\nkind = "ellipse"\n[simulation]\nsample_time_s = 1e-9\n', "sample_time_s: must be in [0.0001, 0.1] s"),
])
def test_bad_scenario_files(tmp_path, content, message):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(content)
    out = dobdrive("run", "--scenario", str(bad))
    assert out.returncode == 2 and message in out.stderr, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


def test_params_show_and_your_own_car(tmp_path):
    text = dobdrive("params", "show", "table1", check=True).stdout
    assert "oversteer" in text and "critical speed" in text and "53.9 km/h" in text
    data = json.loads(dobdrive("params", "show", "eq21", "--json", check=True).stdout)
    assert data["steer"] == "understeer" and data["characteristic_speed_kmh"] > 90
    car = tmp_path / "mycar.toml"
    from dobdrive.agent.params import EQ21

    fields = {**EQ21.as_dict(), "name": "mycar", "cornering_stiffness_rear_npr": -3.0}
    car.write_text("\n".join(f'{k} = "{v}"' if isinstance(v, str) else f"{k} = {v}" for k, v in fields.items()))
    bad = dobdrive("run", "--params", str(car))
    assert bad.returncode == 2 and "params file mycar.toml: cornering_stiffness_rear_npr: must be in (0" in bad.stderr


@pytest.mark.parametrize("script", sorted((REPO / "scenarios" / "examples").glob("*.py")), ids=lambda p: p.name)
def test_examples_run_as_they_are(script, tmp_path):
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    if script.name != "my_pd.py":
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


def test_view_without_a_display_says_so(tmp_path):
    record = tmp_path / "r.rrd"
    dobdrive("run", "--duration-s", "2", "--rerun", str(record), check=True)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    out = dobdrive("view", str(record), env=env)
    assert out.returncode == 2 and "no display" in out.stderr and "--png" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    live = dobdrive("run", "--duration-s", "2", "--view", env=env)
    assert live.returncode == 2 and "no display" in live.stderr and len(live.stderr.strip().splitlines()) == 1


def test_realtime_paces_the_loop_to_the_wall_clock_and_changes_nothing_else():
    """``--realtime F`` runs t simulated seconds in no less than t / F of wall time (a lower bound: pacing only
    waits), with the same result as the run at full speed."""
    args = ("run", "--scenario", "paper-crosswind", "--duration-s", "2", "--json", "--no-progress")
    free = json.loads(dobdrive(*args).stdout)
    for factor, at_least_s in (("1", 2.0), ("4", 0.5)):
        paced = json.loads(dobdrive(*args, "--realtime", factor).stdout)
        assert paced["wall_s"] >= at_least_s - 0.02, (factor, paced["wall_s"])
        assert paced["rms_lateral_m"] == free["rms_lateral_m"] and paced["steps"] == free["steps"] == 200


def test_no_parser_takes_abbreviated_options():
    """Every parser, sub-parsers included (``net import``, ``params show``), refuses abbreviations."""
    from dobdrive.scenarios.cli.main import _build_parser

    seen = []

    def walk(parser, where):
        seen.append(where)
        assert parser.allow_abbrev is False, where
        for action in parser._actions:
            if action.__class__.__name__ == "_SubParsersAction":
                for name, sub in action.choices.items():
                    walk(sub, f"{where} {name}")

    walk(_build_parser(), "dobdrive")
    assert {"dobdrive run", "dobdrive net import", "dobdrive params show", "dobdrive sweep"} <= set(seen)


def test_table2_with_a_file_controller_and_a_road_the_paper_does_not_have(tmp_path):
    """Issue 23: the command in my_pd.py's docstring crashed in the text table (KeyError); the clothoid
    highway's footer cited the paper's 0.51; its case names ("80 km/h, ...") made --rerun fail."""
    text = dobdrive("table2", "--controller", "pd", MY_PD, "--host", "none", "--duration-s", "2", check=True).stdout
    header = next(line for line in text.splitlines() if line.startswith("case"))
    assert header.split()[-1] == "MyPD" and "Traceback" not in text
    folder = tmp_path / "records"
    folder.mkdir()
    out = dobdrive("table2", "--scenario", "clothoid-highway", "--host", "none", "--duration-s", "30",
                   "--rerun", str(folder), "--no-progress", check=True)
    assert "paper: 0.51" not in out.stdout and "the paper has no figure for this road" in out.stdout
    names = sorted(p.name for p in folder.iterdir())
    assert len(names) == 4 and all(n.startswith("table2_") and n.endswith(".rrd") and "/" not in n for n in names)
    assert names == sorted(set(names)) and "table2_80_km_h_1600_kg.rrd" in names, names
    assert sorted(p.name for p in tmp_path.iterdir()) == ["records"]  # nothing outside the folder
    from dobdrive.scenarios.output.recording import check_recording

    for name in names:
        check_recording(folder / name)


def test_printed_hints_quote_paths_and_a_run_names_its_own_car(tmp_path):
    """Issue 23: ``dobdrive view my runs/x.rrd`` could not be pasted; ``--params my-car.toml`` printed
    "m=2000 kg" without saying whose car it was."""
    import shlex

    folder = tmp_path / "my runs"
    folder.mkdir()
    record = folder / "x.rrd"
    out = dobdrive("run", "--host", "none", "--duration-s", "1", "--rerun", str(record), "--no-progress", check=True)
    hint = next(line for line in out.stdout.splitlines() if line.startswith("recording:"))
    assert f"dobdrive view {shlex.quote(str(record))})" in hint and "'" in hint
    from dobdrive.agent.params import EQ21

    car = tmp_path / "my-car.toml"
    fields = {**EQ21.as_dict(), "name": "my-car", "nominal_mass_kg": 1500.0}
    car.write_text("\n".join(f'{k} = "{v}"' if isinstance(v, str) else f"{k} = {v}" for k, v in fields.items()))
    line = dobdrive("run", "--host", "none", "--duration-s", "1", "--params", str(car), check=True).stdout.splitlines()[0]
    assert "m=2000 kg (params my-car):" in line, line
    plain = dobdrive("run", "--host", "none", "--duration-s", "1", check=True).stdout.splitlines()[0]
    assert "params" not in plain  # the default set is not named


def test_ctrl_c_reaches_dobdrive_started_as_a_background_job():
    """Issue 23: a shell starts a background job with SIGINT ignored, and `kill -INT` was then ignored entirely
    (the run went to its end, exit 0). An interrupt is an interrupt."""
    import signal
    import time

    from conftest import dobdrive_command

    proc = subprocess.Popen(dobdrive_command("run", "--host", "none", "--duration-s", "30", "--realtime", "1", "--json",
                                             "--no-progress"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    time.sleep(5.0)  # past the start-up (imports) on a loaded machine; the run itself lasts 30 s
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    summary = json.loads(out)
    assert summary["status"] == "interrupted" and summary["steps"] < 3000
    assert err.strip().splitlines() == ["dobdrive: interrupted"]


def _peak_rss_mb(*args) -> float:
    """Peak resident memory [MB] of one ``dobdrive`` process, its own: started by a small helper that forks it
    (wait4 straight from this process would report at least this test process's own memory, which Linux
    carries into a child's peak across exec)."""
    from conftest import dobdrive_command

    from dobdrive.scenarios.cli.bench_memory import peak_rss_command

    done = subprocess.run(peak_rss_command(dobdrive_command(*args)), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return int(done.stderr.strip().splitlines()[-1].removeprefix("peak_rss_kb=")) / 1024.0


def test_an_hour_runs_in_the_memory_of_a_minute():
    """Issue 23: a 2 h run peaked at 288 MB against 81 MB for 60 s (the whole trace in memory). Now the trace keeps
    a bounded tail and the summary is online: an hour (360,000 samples) within 1.5x of a minute's peak (the
    bound of the issue; `dobdrive bench --only soak` measures the day). Memory is no timing: the peak is the
    same from run to run within a few MB."""
    minute = _peak_rss_mb("run", "--host", "none", "--duration-s", "60", "--no-progress")
    hour = _peak_rss_mb("run", "--host", "none", "--duration-s", "3600", "--no-progress")
    assert hour <= 1.5 * minute, (minute, hour)
    from dobdrive.scenarios.config import load_scenario

    assert load_scenario("paper-ellipse").with_overrides(duration_s=86400.0).steps == 8_640_000  # a day may be asked
    week = dobdrive("run", "--host", "none", "--duration-s", "604801")
    assert week.returncode == 2 and "duration_s: must be in (0, 604800] s (got 604801)" in week.stderr


@pytest.mark.parametrize("flag, word, toml, label, file_label", [
    ("--kp", "nan", "[controller]\nkp = nan\n", "kp", "kp"),
    ("--speed-kmh", "400", "[[cases]]\nspeed_kmh = 400\n", "speed_kmh", "cases[0].speed_kmh"),
    ("--speed-kmh", "fast", '[vehicle]\nspeed_kmh = "fast"\n', "speed_kmh", "speed_kmh"),
    ("--vehicles", "2.5", "[traffic]\ntraffic_vehicles = 2.5\n", "traffic_vehicles", "traffic_vehicles"),
    ("--pd-form", "forward", '[controller]\npd_form = "forward"\n', "pd_form", "pd_form"),
    ("--duration-s", "-1", "[simulation]\nduration_s = -1\n", "duration_s", "duration_s"),
    ("--lane", "40", "[path]\nlane = 40\n", "route_lane", "route_lane"),
    ("--wind-n", "1e6", "[[crosswind]]\nstart_m = 0\nend_m = 10\nforce_n = 1e6\n", "crosswind.force_n",
     "crosswind[0].force_n"),
])
def test_a_flag_out_of_range_is_the_schema_line_a_file_gets_before_anything_runs(flag, word, toml, label, file_label,
                                                                                 tmp_path):
    """Issue 26: a scenario field's flag is checked by the schema as the command line is read (the unknown
    scenario and the recording after it are never reached), with the line the same value gets in a file."""
    out = dobdrive("run", "--scenario", "no-such-scenario", flag, word, "--rerun", "x.rrd", cwd=tmp_path)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert out.stderr.startswith(f"dobdrive: error: {label}: ") and not list(tmp_path.iterdir())
    scenario = tmp_path / "bad.toml"
    scenario.write_text('[path]\nkind = "ellipse"\n' + toml.replace("[path]\n", ""))
    from_file = dobdrive("run", "--scenario", str(scenario))
    assert from_file.returncode == 2 and from_file.stderr.startswith(f"dobdrive: error: {file_label}: ")
    assert out.stderr.removeprefix(f"dobdrive: error: {label}") == \
        from_file.stderr.removeprefix(f"dobdrive: error: {file_label}")


@pytest.mark.parametrize("signum, status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_an_interrupt_during_the_interpreters_shutdown_ends_it_quietly(signum, status):
    """The command is done, the interpreter shuts down (rerun flushes its global state in an exit hook; here a
    hook that takes three seconds stands for it), and an interrupt lands then, again and again: the process ends
    at once with the interrupt's status, its output complete, and no traceback."""
    script = ("import atexit, sys, time\n"
              "atexit.register(time.sleep, 3.0)  # registered first: runs last, after every other exit hook\n"
              "from dobdrive.scenarios.cli import main\n"
              "sys.argv = ['dobdrive', '--version']\n"
              "sys.exit(main())\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    first = proc.stdout.readline()  # the version is printed (unbuffered) inside main(); 0.2 s later main() has
    time.sleep(0.2)  # returned and the three-second hook runs
    started = time.monotonic()
    while proc.poll() is None and time.monotonic() - started < 10.0:
        proc.send_signal(signum)
        time.sleep(0.05)
    rest, err = proc.communicate(timeout=30)
    assert proc.returncode == status, err
    assert first.startswith("dobdrive ") and rest == "", (first, rest)
    assert "Traceback" not in err and "Exception ignored" not in err, err
