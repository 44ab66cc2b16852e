"""The command line: bad input is one line on stderr and exit code 2, never a traceback."""

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vsdemo.config import ConfigError, config_from_data, load_run_config

APP = Path(__file__).resolve().parent.parent / "app.py"


def run_app(*args, cwd=None):
    return subprocess.run([sys.executable, str(APP), *args], capture_output=True, text=True, cwd=cwd, timeout=300)


BAD_INPUTS = [
    (["--headless", "--scenario", "nope", "--out", "{tmp}/o"], "unknown scenario 'nope'"),
    (["--headless", "--set", "controller.foo=1", "--out", "{tmp}/o"], "controller.foo: unknown config field"),
    (["--headless", "--set", "camera.width=0", "--out", "{tmp}/o"],
     "camera.width: unknown config field; did you mean camera.width_px?"),
    (["--headless", "--set", "controller.com.kp=abc", "--out", "{tmp}/o"], "controller.com.kp: must be a number"),
    (["--headless", "--set", "controller.com.kp=-1", "--out", "{tmp}/o"], "controller.com.kp: must be in [0.0, 100000.0]"),
    (["--headless", "--set", "controller.com.kp=1e308", "--out", "{tmp}/o"],
     "controller.com.kp: must be in [0.0, 100000.0], got 1e+308"),
    (["--headless", "--set", "sim.command=velocity", "--out", "{tmp}/o"], "sim.command: must be one of torque, position"),
    (["--headless", "--set", "sim.physics_substeps=0", "--out", "{tmp}/o"], "sim.physics_substeps: must be in [1, 50]"),
    (["--headless", "--set", "sim.physics_substeps=2.5", "--out", "{tmp}/o"], "sim.physics_substeps: must be an integer"),
    (["--headless", "--set", "push.force_N=[1, 2]", "--out", "{tmp}/o"], "push.force_N: must be a list of 3 values"),
    (["--headless", "--set", "controller.joint_limits.safety_fraction=0.2", "--out", "{tmp}/o"],
     "safety_fraction: must be < interactive_fraction"),
    (["--headless", "--set", "noequals", "--out", "{tmp}/o"], "expected FIELD=VALUE, FIELD like controller.com.kp"),
    (["--headless", "--config", "{tmp}/missing.yaml", "--out", "{tmp}/o"], "no such config file"),
    (["--headless", "--scenario", "stand"], "--headless needs --out DIR"),
    (["--headless", "--duration", "-3", "--out", "{tmp}/o"], "--duration (duration_s): must be in (0.0, 86400.0]"),
    (["--headless", "--duration", "0.001", "--out", "{tmp}/o"], "--duration (duration_s): must be at least one control period (0.005 s)"),
    (["--headless", "--robot", "nao", "--out", "{tmp}/o"], "unknown robot 'nao'"),
    (["--headless", "--duration", "ten", "--out", "{tmp}/o"], "argument --duration: invalid float value"),
    (["--no-such-flag"], "unrecognized arguments: --no-such-flag"),
    (["--runs", "{tmp}/afile", "--port", "0"], "--runs {tmp}/afile: exists and is not a folder"),
    (["--headless", "--port", "8081", "--out", "{tmp}/o"], "--port: for the UI only, leave out --headless"),
    (["--headless", "--set", "sim.command=position", "--out", "{tmp}/o"],
     "sim.command: position needs physics steps of at most 1 ms, got 5 ms; set sim.physics_substeps >= 5"),
    (["--headless", "--set", "controller=1", "--out", "{tmp}/o"], "error: controller: expected a mapping, got int"),
    (["--headless", "--set", "=3", "--out", "{tmp}/o"], "expected FIELD=VALUE, FIELD like controller.com.kp"),
    (["--headless", "--set", "controller..kp=3", "--out", "{tmp}/o"], "expected FIELD=VALUE"),
    (["--headless", "--seed", "-3", "--out", "{tmp}/o"], "--seed (seed): must be >= 0, got -3"),
    (["--headless", "--set", "seed=-3", "--out", "{tmp}/o"], "error: seed: must be >= 0, got -3"),
    (["--headless", "--config", "{tmp}", "--out", "{tmp}/o"], "is a folder, not a config file"),
    (["--out", "{tmp}/o", "--video"], "--out, --video: for recorded runs only, add --headless"),
    (["--scenario", "gaze", "--duration", "3", "--port", "0"], "--duration: for recorded runs only, add --headless"),
    (["--headless", "--scenario", "gaze", "--set", "gaze.desired_px=[1e9, 0]", "--out", "{tmp}/o"],
     "gaze.desired_px: must be inside the 320x240 image"),
    (["--headless", "--scenario", "fov", "--set", "fov.interactive_px=200", "--out", "{tmp}/o"],
     "fov.interactive_px: must be < half the 320x240 image's smaller side (120)"),
    (["--headless", "--scenario", "gaze_occlusion", "--set", "wall.half_extents_m=[-0.1, 1, 1]", "--out", "{tmp}/o"],
     "wall.half_extents_m: must all be > 0"),
    (["--headless", "--scenario", "hand_pbvs_model_error", "--set",
      "hand.goals=[{t_s: 4, position_m: [0.4, -0.2, 1], rpy_rad: [0, 0, 0]}, "
      "{t_s: 0, position_m: [0.4, -0.2, 1], rpy_rad: [0, 0, 0]}]", "--out", "{tmp}/o"],
     "hand.goals[1].t_s: goals must be in time order, got 0.0 after 4.0"),
    (["--headless", "--scenario", "gaze", "--set", "scenario=stand", "--out", "{tmp}/o"],
     "--set scenario: choose a scenario with --scenario NAME"),
    (["--headless", "--scenario", "push", "--set", "push.force_N=[0, 1e30, 0]", "--out", "{tmp}/o"],
     "push.force_N: its norm must be at most 300 N, got 1e+30"),
    (["--list-scenarios", "--headless"], "--list-scenarios: takes no other option"),
    (["--headless", "--out", ""], "argument --out: an empty path (to record here, say --out .)"),
    (["--headless", "--scenario", "gaze", "--set", "camera.rate_hz=1000", "--out", "{tmp}/o"],
     "camera.rate_hz: at most one frame per control period (200 Hz), got 1000"),
    (["--headless", "--robot", "../robots/jvrc1", "--out", "{tmp}/o"], "unknown robot '../robots/jvrc1'"),
    (["--headless", "--scenario", "hand_pbvs_model_error", "--set", "model_error.joint=FOO", "--out", "{tmp}/o"],
     "model_error.joint: unknown joint 'FOO'"),
    (["--headless", "--scenario", "hand_pbvs_model_error", "--set", "hand.hand=left_foot", "--out", "{tmp}/o"],
     "hand.hand: robot jvrc1 has no hand 'left_foot'"),
    # in a section switched off too: a saved config must not carry them to a run that turns it on
    (["--headless", "--scenario", "gaze", "--set", "model_error.joint=FOO", "--out", "{tmp}/o"],
     "model_error.joint: unknown joint 'FOO'"),
    (["--headless", "--scenario", "gaze", "--set", "hand.hand=left_foot", "--out", "{tmp}/o"],
     "hand.hand: robot jvrc1 has no hand 'left_foot'"),
    (["--headless", "--scenario", "gaze", "--set", "hand.hand=left_hand", "--out", "{tmp}/o"],  # (camera on)
     "hand.hand: robot jvrc1 has no marker 'left_hand'"),
    (["--headless", "--config", "{tmp}/gazee.yaml", "--out", "{tmp}/o"], "scenario: unknown scenario 'gazee'"),
    (["--headless", "--set", "initial_posture=[{joint: FOO, angle_rad: 0.0}]", "--out", "{tmp}/o"],
     "initial_posture[0].joint: unknown joint 'FOO'"),
    (["--host", "", "--port", "0"], "--host: an empty address (this machine only: --host 127.0.0.1)"),
    (["--host", "999.1.1.1", "--port", "8100"],  # the address to change, not the port
     "cannot serve the UI on 999.1.1.1:8100: no such address or host name (--host, e.g. 127.0.0.1)"),
    (["--host", "192.0.2.1", "--port", "8100"],  # (TEST-NET-1: an address, not this machine's)
     "cannot serve the UI on 192.0.2.1:8100: the address is not one of this machine's (--host, e.g. 127.0.0.1)"),
    (["report"], "usage: python app.py report DIR"),
    (["compare", "{tmp}"], "usage: python app.py compare DIR1 DIR2"),
]


@pytest.mark.parametrize("args,message", BAD_INPUTS, ids=[m for _, m in BAD_INPUTS])
def test_bad_input_is_one_line_exit_2(tmp_path, args, message):
    (tmp_path / "afile").write_text("")
    (tmp_path / "gazee.yaml").write_text("scenario: gazee\n")
    r = run_app(*[a.replace("{tmp}", str(tmp_path)) for a in args])
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert message.replace("{tmp}", str(tmp_path)) in lines[0]
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()  # nothing written on bad input


@pytest.mark.parametrize("content,message", [(b"controller: [unclosed\n", "not valid YAML"),
                                             (b"\xff\xfe\x00binary", "cannot read it as a text file"),
                                             (b"duration_s: 0.2\nduration_s: 5\n", "(line 2): duration_s given twice")])
def test_bad_config_file_is_one_line(tmp_path, content, message):
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(content)
    r = run_app("--headless", "--config", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr


def test_non_empty_out_dir_is_never_overwritten(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    r = run_app("--headless", "--duration", "0.05", "--out", str(out))
    assert r.returncode == 2 and "not empty" in r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


@pytest.mark.parametrize("command", ["report", "compare"])
def test_results_commands_have_help(command):
    r = run_app(command, "--help")
    assert r.returncode == 0 and r.stdout.startswith(f"usage: python app.py {command} ") and not r.stderr


def test_help_names_the_results_commands():
    r = run_app("--help")
    assert r.returncode == 0 and "python app.py report DIR" in r.stdout and "python app.py compare DIR1 DIR2" in r.stdout


def test_a_missing_package_is_named_in_one_line():
    """Run without the requirements installed (here PyYAML made unimportable): what to install."""
    code = ("import runpy, sys; sys.modules['yaml'] = None; sys.argv = ['app.py', '--help']; "
            f"runpy.run_path({str(APP)!r}, run_name='__main__')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        "error: Python module 'yaml' not found: pip install -r requirements.txt"], r.stderr


def test_ctrl_c_while_importing_is_one_line_and_a_missing_module_of_ours_a_traceback():
    """Ctrl-C during the imports (a second or two): "interrupted", exit 130. A missing vsdemo
    module is a broken checkout, not a package to install: its traceback is kept."""
    prelude = ("import builtins, runpy, sys; real = builtins.__import__\n"
               "def fake(name, *a, **k):\n"
               "    if name == 'vsdemo.cli': raise {exc}\n"
               "    return real(name, *a, **k)\n"
               f"builtins.__import__ = fake; sys.argv = ['app.py', '--help']; runpy.run_path({str(APP)!r}, "
               "run_name='__main__')\n")
    r = subprocess.run([sys.executable, "-c", prelude.format(exc="KeyboardInterrupt")], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 130 and r.stderr.strip() == "interrupted", r.stderr
    r = subprocess.run([sys.executable, "-c", prelude.format(exc="ModuleNotFoundError(name='vsdemo.cli')")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "Traceback" in r.stderr and "pip install" not in r.stderr, r.stderr


def test_list_scenarios():
    r = run_app("--list-scenarios")
    assert r.returncode == 0
    names = [line.split()[0] for line in r.stdout.splitlines() if not line.startswith(" ")]
    assert names == sorted(names) and {"stand", "push", "gaze_occlusion", "fov"} <= set(names)
    # each with the first sentence of its config file's header ("Sec. III" does not end one)
    assert re.search(r"^stand +stand still in half-sitting", r.stdout, re.M)
    assert re.search(r"^fov +\(paper Sec\. III, eq\. 23\): the gaze follows", r.stdout, re.M)


def test_headless_run_writes_summary(tmp_path):
    out = tmp_path / "deep" / "run"
    r = run_app("--headless", "--scenario", "stand", "--duration", "0.5", "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""  # --quiet: nothing on stderr, not even PyBullet's build-time line
    assert re.fullmatch(rf"{re.escape(str(out / 'summary.json'))}: 0.50 s simulated, RTF \d+\.\d\d, success passed\n",
                        r.stdout), r.stdout
    s = json.loads((out / "summary.json").read_text())
    for key in ("complete", "fell", "sim_time_s", "wall_time_s", "realtime_factor", "tick_ms",
                "qp_failures", "max_foot_slip_m"):
        assert key in s
    assert s["complete"] is True and s["fell"] is False
    assert s["sim_time_s"] == pytest.approx(0.5)
    assert isinstance(s["realtime_factor"], float) and s["realtime_factor"] > 0
    assert set(s["tick_ms"]) >= {"median", "p99"}
    assert s["duration_s"] == pytest.approx(0.5)  # what the run was to reach (a full disk: it tells)
    assert (out / "config.yaml").is_file()
    # The saved config repeats the run: it loads back to the same resolved config.
    assert load_run_config(config_file=out / "config.yaml") == load_run_config("stand", assignments=["duration_s=0.5"])


def test_a_config_file_naming_its_scenario_starts_from_that_scenarios_file(tmp_path):
    """``scenario: gaze`` in a partial config file (no --scenario): the gaze scenario's settings
    under the file's own (it ran with none of them and failed "the task was off"); a full saved
    config, every field set, loads as it is; --scenario still goes on top of the file."""
    import yaml

    from vsdemo.config import to_plain

    partial = tmp_path / "partial.yaml"
    partial.write_text("scenario: gaze\nduration_s: 1\n")
    assert load_run_config(config_file=partial) == load_run_config("gaze", assignments=["duration_s=1"])
    saved = to_plain(load_run_config("gaze_occlusion", assignments=["gaze.weight=7", "fov.enabled=true"]))
    full = tmp_path / "full.yaml"
    full.write_text(yaml.safe_dump(saved))
    assert to_plain(load_run_config(config_file=full)) == saved
    # with --scenario, the file's own scenario does not come under it
    assert load_run_config("stand", config_file=partial) == load_run_config("stand", assignments=["duration_s=1"])
    with pytest.raises(ConfigError, match=r"^gaze\.wieght: unknown config field; did you mean gaze\.weight\?"):
        config_from_data({**saved, "gaze": {**saved["gaze"], "wieght": 1.0}})  # (robot files are built so too)


def test_the_figure_script_names_its_runs_on_a_bad_name():
    script = APP.parent / "scripts" / "make_readme_figures.py"
    r = subprocess.run([sys.executable, str(script), "gaze", "nope"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "unknown run(s) nope; the runs are: gaze," in r.stderr and "Traceback" not in r.stderr
    assert not r.stdout  # nothing made before the check


def test_set_overrides_and_yaml_numbers():
    cfg = load_run_config("stand", assignments=["controller.com.kp=30", "controller.osqp_eps=1e-4"])
    assert cfg.controller.com.kp == 30.0 and cfg.controller.osqp_eps == 1e-4
    with pytest.raises(ConfigError, match="^controller.com.weight: must be a number"):
        load_run_config("stand", assignments=["controller.com.weight=[1]"])


def test_overwrite_replaces_a_previous_run_and_nothing_else(tmp_path):
    out = tmp_path / "run"
    assert run_app("--headless", "--duration", "0.3", "--out", str(out), "--quiet").returncode == 0
    (out / "notes.txt").write_text("mine")
    r = run_app("--headless", "--duration", "0.2", "--out", str(out), "--quiet", "--overwrite")
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "summary.json").read_text())["sim_time_s"] == pytest.approx(0.2)
    assert (out / "notes.txt").read_text() == "mine"


def test_bench_refuses_an_unknown_section(capsys):
    from vsdemo.bench import main

    with pytest.raises(SystemExit) as exit_info:
        main(["--sections", "tick,sovlers"])
    assert exit_info.value.code == 2
    assert "unknown section(s) sovlers; the sections are: tick, solvers, balance, tsid, ui" in capsys.readouterr().err


@pytest.mark.parametrize("argv,message", [
    (["abc"], "WINDOW_S must be a positive number of seconds, got 'abc'"),
    (["0"], "WINDOW_S must be a positive number of seconds, got '0'"),
    (["5", "nosuch"], "unknown scenario 'nosuch'"),
    (["5", "gaze", "sim.physics_substeps=x"], "sim.physics_substeps: must be an integer, got 'x'"),
])
def test_bench_ui_bad_input_is_one_line_before_any_browser(capsys, argv, message):
    from vsdemo.bench_ui import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and len(err.strip().splitlines()) == 1


def test_bench_ui_help(capsys):
    from vsdemo.bench_ui import main

    assert main(["--help"]) == 0
    assert capsys.readouterr().out.startswith("usage: python -m vsdemo.bench_ui [WINDOW_S [SCENARIO")


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="CPU times come from /proc")
def test_bench_ui_splits_the_cores_by_process_tree():
    """A child that burns 0.5 s of CPU counts as the loop when it is the loop's process, as the
    browser when it is any other child (CPU time of the process trees, from /proc, whose tick
    accounting may count a few 10 ms ticks short: 0.29 s of a 0.3 s burn was seen)."""
    from vsdemo.bench_ui import _cpu_seconds

    burn = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.5: pass\ntime.sleep(60)"
    children = [subprocess.Popen([sys.executable, "-c", burn]) for _ in range(2)]
    loop, other = children
    try:
        deadline = time.monotonic() + 30
        while (cpu := _cpu_seconds(loop.pid))["loop"] < 0.45 or _cpu_seconds(other.pid)["loop"] < 0.45:
            assert time.monotonic() < deadline, cpu
            time.sleep(0.1)
        cpu = _cpu_seconds(loop.pid)
        assert 0.3 <= cpu["loop"] < 1.5 and cpu["browser"] >= 0.3 and cpu["ui"] > 0, cpu
        swapped = _cpu_seconds(other.pid)
        assert 0.3 <= swapped["loop"] < 1.5 and swapped["browser"] >= 0.3, swapped
    finally:
        for child in children:
            child.kill()
            child.wait()


def test_bench_json_has_the_keys_the_performance_issue_asks(tmp_path, capsys):
    """``--json``: ratio_vs_tsid (null when TSID is not built), tick_ms {median, p99} of the
    gaze_occlusion tick, realtime_factor per scenario, peak memory (a short --quick run)."""
    from vsdemo.bench import main

    out = tmp_path / "bench.json"
    assert main(["--quick", "--sections", "tick,tsid", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert set(r["tick_ms"]) == {"median", "p99"} and 0 < r["tick_ms"]["median"] <= r["tick_ms"]["p99"]
    assert r["tick_ms"] == r["tick"]["gaze_occlusion"]["tick_ms"]
    assert set(r["realtime_factor"]) == {"stand", "gaze", "gaze_occlusion"}
    assert all(v > 0 for v in r["realtime_factor"].values())
    assert r["peak_memory_mb"] > 50
    if "skipped" in r["tsid"]:  # TSID is a benchmark-only build (benchmarks/build_tsid.sh)
        assert r["ratio_vs_tsid"] is None
    else:
        assert r["ratio_vs_tsid"] == pytest.approx(r["tsid"]["ours_ms"]["median"] / r["tsid"]["tsid_ms"]["median"])
    printed = capsys.readouterr().out
    assert "controller tick     gaze_occlusion" in printed
    # the goals it measured, each judged against the issue's target
    by_goal = {g["goal"]: g for g in r["goals"]}
    p99 = by_goal["controller tick p99, gaze_occlusion [ms]"]
    assert p99["measured"] == r["tick_ms"]["p99"] and p99["met"] == (r["tick_ms"]["p99"] <= 1.0)
    rtf = by_goal["headless real-time factor, gaze_occlusion, camera in the loop"]
    assert rtf["measured"] == r["realtime_factor"]["gaze_occlusion"]
    ratio = by_goal.get("controller tick median vs TSID's, same problem")
    assert (ratio is None) == (r["ratio_vs_tsid"] is None)  # only what the run measured
    assert not any("browser" in g for g in by_goal)  # the ui section did not run
    assert "goals of the performance issue" in printed
    for g in r["goals"]:  # each printed with its measured value and verdict
        assert f"measured {g['measured']:.3g}: {'met' if g['met'] else 'NOT met'}" in printed, g


def test_an_interrupted_balance_run_ends_the_bench(monkeypatch):
    """A push run stopped by Ctrl-C or SIGTERM before its push must not count as survived."""
    import vsdemo.bench as bench

    monkeypatch.setattr(bench, "run_headless", lambda cfg, show_progress: {"stopped_reason": "interrupted"})
    with pytest.raises(KeyboardInterrupt):
        bench.bench_balance([60.0])


IMPORT_QUIETLY = """import os, sys
sys.path[:0] = sys.argv[1:]
try:
    from vsdemo import quiet_pybullet
    print(quiet_pybullet.pybullet.__name__)
except ImportError as exc:
    print("ImportError", exc)
os.write(2, b"fd 2 after\\n")
print("sys.stderr after", file=sys.stderr)
"""


def _import_quietly(tmp_path, fake_pybullet=None):
    """stdout and stderr of a fresh Python that imports vsdemo.quiet_pybullet (with a fake pybullet
    module first on the path when given: its source)."""
    script = tmp_path / "imp.py"
    script.write_text(IMPORT_QUIETLY)
    paths = [str(APP.parent)]
    if fake_pybullet is not None:
        (tmp_path / "fake").mkdir()
        (tmp_path / "fake" / "pybullet.py").write_text(fake_pybullet)
        paths.insert(0, str(tmp_path / "fake"))
    r = subprocess.run([sys.executable, str(script), *paths], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout, r.stderr


def test_pybullet_is_imported_without_its_build_time_line(tmp_path):
    """vsdemo.quiet_pybullet swallows the line PyBullet's C module prints on stderr at import; stderr
    works again after it."""
    out, err = _import_quietly(tmp_path)
    assert out.strip() == "pybullet" and err == "fd 2 after\nsys.stderr after\n", err
    plain = subprocess.run([sys.executable, "-c", "import pybullet"], capture_output=True, text=True, timeout=120)
    assert plain.stderr.startswith("pybullet build time")  # TEETH: the line the module removes


def test_what_else_the_pybullet_import_prints_is_passed_on(tmp_path):
    fake = ("import os\nos.write(2, b'pybullet build time: now\\nsomething to know\\n')\n"
            "raise ImportError('no such build')\n")
    out, err = _import_quietly(tmp_path, fake)
    assert out.strip() == "ImportError no such build"
    assert err == "something to know\nfd 2 after\nsys.stderr after\n", err


def test_compare_with_a_corrupt_summary_names_the_file(tmp_path):
    for name, text in (("a", '{"fell": false}'), ("b", '{"fell": false,\n')):
        (tmp_path / name).mkdir()
        (tmp_path / name / "summary.json").write_text(text)
    r = run_app("compare", str(tmp_path / "a"), str(tmp_path / "b"))
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith(f"error: {tmp_path / 'b' / 'summary.json'}: not a valid summary.json")


def test_compare_keeps_its_columns_with_a_metric_one_run_lacks(tmp_path):
    """A metric only B has (a task A had off) shows "-" for A in the columns, a long number
    included; a NaN in both (no sample) is no difference; a long text goes below its name."""
    from vsdemo.headless import compare

    summaries = {"a": {"rtf": 2.0, "gaze_error": float("nan"), "fall_time_s": None, "scenario": "stand",
                       "fell": False, "reason": "x" * 14, "null_in_a": None},
                 "b": {"rtf": 3.5, "gaze_error": float("nan"), "fall_time_s": 1.25, "scenario": "hand_pbvs_model_error",
                       "fell": True, "reason": "y" * 14,
                       "tasks": {"hand": {"final_error_m": 0.0002126674887075787, "enabled": True}}}}
    for name, summary in summaries.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "summary.json").write_text(json.dumps(summary))
    table = compare(tmp_path / "a", tmp_path / "b").splitlines()
    rows = {line.split()[0]: line for line in table[1:] if not line.startswith(" ")}
    assert set(rows) == {"rtf", "fall_time_s", "scenario", "tasks.hand.final_error_m", "tasks.hand.enabled",
                         "fell", "reason", "null_in_a"}
    b_column_end = table[0].index(" B ") + 2  # the header's "B" ends B's column
    for key in ("rtf", "fall_time_s", "tasks.hand.final_error_m", "tasks.hand.enabled"):
        b_cell = rows[key].split()[2]
        assert rows[key].index(b_cell) + len(b_cell) == b_column_end, rows[key]
    assert rows["tasks.hand.final_error_m"].split()[1:] == ["-", "0.000212667"]
    assert rows["fall_time_s"].split()[1:] == ["null", "1.25"]
    assert rows["rtf"].split()[1:] == ["2", "3.5", "+1.5"]
    assert rows["fell"].split()[1:] == ["False", "True"]  # no difference of booleans
    assert rows["reason"].split()[1:] == ["x" * 14, "y" * 14]  # 14 characters: still in the columns
    assert rows["null_in_a"].split()[1:] == ["null", "-"]  # null in one run, absent in the other
    assert table[table.index("scenario") + 1:][:2] == ["  A: stand", "  B: hand_pbvs_model_error"]


def test_an_output_folder_that_refuses_files_is_one_line(tmp_path, monkeypatch):
    """An existing, empty --out on a read-only file system (simulated: root writes anyway):
    refused before the run, in one line."""
    import errno
    import tempfile

    from vsdemo.record import OutputDirError, prepare_output_dir

    def refuse(*_, **__):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(tempfile, "TemporaryFile", refuse)
    with pytest.raises(OutputDirError, match=r"^--out .*: cannot write there \(Read-only file system\)$"):
        prepare_output_dir(tmp_path)


def _disk_fills_up(monkeypatch, after_chunks: int, summary_too: bool):
    import errno

    import vsdemo.headless
    import vsdemo.logger

    write_chunk, written = vsdemo.logger._write_npz_atomic, []

    def full(path, *args):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    def chunk(path, arrays):
        if len(written) >= after_chunks:
            full(path)
        written.append(path)
        write_chunk(path, arrays)

    monkeypatch.setattr(vsdemo.logger, "_write_npz_atomic", chunk)
    if summary_too:
        monkeypatch.setattr(vsdemo.headless, "write_json_atomic", full)


@pytest.mark.parametrize("summary_too", [False, True], ids=["log", "log and summary"])
def test_a_full_disk_stops_the_run_in_one_line(tmp_path, monkeypatch, capsys, summary_too):
    """The disk fills up after the first chunk of the log: the run stops, exit 1, one line; the
    summary says why when it can still be written; the log stays readable either way."""
    from vsdemo.cli import main
    from vsdemo.logger import read_log

    _disk_fills_up(monkeypatch, after_chunks=1, summary_too=summary_too)
    out = tmp_path / "run"
    assert main(["--headless", "--duration", "3", "--quiet", "--out", str(out)]) == 1
    err = capsys.readouterr()
    if summary_too:
        assert err.err.strip() == f"error: {out / 'summary.json'}: No space left on device (the run stopped)"
    else:
        summary = json.loads((out / "summary.json").read_text())
        assert not summary["complete"] and "No space left on device" in summary["stopped_reason"]
        assert "stopped (the output could not be written:" in err.out and not err.err
    assert read_log(out / "log")["t"][-1] >= 0.99


def test_report_on_a_run_folder_it_cannot_write_is_one_line(tmp_path, monkeypatch, capsys):
    from vsdemo.cli import main

    out = tmp_path / "run"
    assert main(["--headless", "--duration", "0.5", "--quiet", "--out", str(out)]) == 0
    _disk_fills_up(monkeypatch, after_chunks=0, summary_too=True)
    capsys.readouterr()
    assert main(["report", str(out)]) == 2
    assert capsys.readouterr().err.strip() == f"error: {out / 'summary.json'}: No space left on device"
    (out / "summary.json").unlink()  # as a run killed before its summary
    assert main(["compare", str(out), str(out)]) == 2
    assert capsys.readouterr().err.strip() == (f"error: {out}: no summary.json yet "
                                               f"(`python app.py report {out}` makes it from the log)")
    (out / "config.yaml").write_text("a: [1\n")  # a broken config names its file once
    assert main(["report", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {out / 'config.yaml'}") and err.count("config.yaml") == 1, err


def test_progress_is_a_rewritten_line_on_a_terminal_and_lines_in_a_file():
    import io

    from vsdemo.headless import Progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    for stream, rewritten in ((Terminal(), True), (io.StringIO(), False)):
        p = Progress(10.0, True, stream)
        p.update(5.0, 1.0, force=True)
        p.update(10.0, 2.0, force=True)
        p.close()
        text = stream.getvalue()
        assert "10.00/10.00 s sim  RTF 5.00" in text and text.endswith("\n")
        assert (text.count("\r"), text.count("\n")) == ((2, 1) if rewritten else (0, 2)), repr(text)


def test_report_of_a_folder_with_a_summary_but_no_log_says_what_it_needs(tmp_path, capsys):
    from vsdemo.cli import main

    (tmp_path / "summary.json").write_text('{"fell": false}')
    assert main(["report", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == (f"error: {tmp_path}: no log/ to recompute the summary from "
                                               "(report needs the run's log/ and config.yaml)")
