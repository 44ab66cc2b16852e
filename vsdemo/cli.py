"""Command line of app.py. Bad input (unknown scenario, bad config field or value, missing file,
unusable output folder) prints one line ``error: ...`` and exits with code 2, no traceback."""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

from .config import ConfigError, available_scenarios, load_robot_config, load_run_config, scenario_description
from .record import OutputDirError, prepare_output_dir, refuse_non_folder

EXIT_USAGE = 2
UI_DEFAULT_SCENARIO = "gaze_occlusion"  # the richest scenario: gaze, wall, occlusion avoidance
UI_DEFAULTS = {"host": "127.0.0.1", "port": 8080, "runs": Path("runs")}
OPTION_FIELDS = {"--duration": "duration_s", "--seed": "seed", "--robot": "robot"}  # options that set a field

class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, not argparse's usage + message
        print(f"error: {message}", file=sys.stderr)
        sys.exit(EXIT_USAGE)

RESULTS_USAGE = {"report": "report DIR", "compare": "compare DIR1 DIR2"}
RESULTS_HELP = {
    "report": "recompute summary.json and the figures from the run's log",
    "compare": "print the summary metrics that differ between two runs",
}
EPILOG = f"""Without --headless: the web UI at the printed URL (scenario {UI_DEFAULT_SCENARIO} unless
--scenario). With --headless: one recorded run into --out (scenario stand unless --scenario).

On recorded runs:
  python app.py {RESULTS_USAGE["report"]:<18} {RESULTS_HELP["report"]}
  python app.py {RESULTS_USAGE["compare"]:<18} {RESULTS_HELP["compare"]}"""


def make_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="app.py", description="Visual servoing in a whole-body QP (Agravante et al., RA-L 2017).",
                epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--headless", action="store_true", help="run a scenario without UI and record it")
    p.add_argument("--scenario", help="scenario name (see --list-scenarios)")
    p.add_argument("--list-scenarios", action="store_true", help="print the scenarios and exit")
    p.add_argument("--config", type=Path,
                   help="a config.yaml to start from (e.g. a recorded run's; one that names its scenario: "
                        "that scenario's file under it); a --scenario and --set apply on top "
                        "(a scenario sets what its file sets, and leaves on what the config has on)")
    p.add_argument("--set", dest="assignments", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a config field, e.g. --set controller.com.kp=30 (repeatable)")
    p.add_argument("--duration", type=float, help="simulated seconds (overrides duration_s)")
    p.add_argument("--seed", type=int, help="random seed (overrides seed)")
    p.add_argument("--robot", help="robot config name (overrides robot)")
    p.add_argument("--out", type=_nonempty_path, help="output folder of a headless run (created; must be new or empty)")
    p.add_argument("--overwrite", action="store_true", help="allow a non-empty --out folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--video", action="store_true", help="headless: also record camera.mp4, external.mp4, preview.gif")
    # (UI options default to None so that --headless can refuse them; the defaults are UI_DEFAULTS)
    p.add_argument("--host", help=f"UI bind address (default {UI_DEFAULTS['host']}: this machine only)")
    p.add_argument("--port", type=int, help=f"UI port (default {UI_DEFAULTS['port']})")
    p.add_argument("--runs", type=Path, metavar="DIR",
                   help=f"UI: where the Record button creates its run folders (default {UI_DEFAULTS['runs']}/)")
    return p


def _nonempty_path(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path (to record here, say --out .)")
    return Path(text)


def verdict(summary: dict) -> str:
    """A run's verdict in a few words: 'success passed', what failed, what the run cannot show
    ('not judged'), or how it stopped."""
    success = summary["success"]
    failures, not_shown = "; ".join(success["failures"]), "; ".join(success.get("not_shown", []))
    if failures:
        words = f"FAILED: {failures}" + (f" (not judged: {not_shown})" if not_shown else "")
    else:
        words = f"not judged: {not_shown}" if not_shown else "passed"
    if summary["complete"]:
        return f"success {words}"
    # a partial run is not judged as passed (its summary says not_shown: it stopped before its end)
    return f"stopped ({summary['stopped_reason']})" + (f", FAILED: {failures}" if failures else "")


def _results_command(argv: list[str]) -> int:
    """``report DIR`` and ``compare DIR1 DIR2``."""
    command, dirs = argv[0], argv[1:]
    usage = f"usage: python app.py {RESULTS_USAGE[command]}"
    if dirs in (["-h"], ["--help"]):
        print(f"{usage}\n\n{RESULTS_HELP[command]}")
        return 0
    wanted = {"report": 1, "compare": 2}[command]
    if len(dirs) != wanted or any(d.startswith("-") for d in dirs):
        print(f"error: {usage}", file=sys.stderr)
        return EXIT_USAGE
    for d in dirs:
        if command == "report" and not (Path(d) / "log").is_dir() and (Path(d) / "summary.json").is_file():
            print(f"error: {d}: no log/ to recompute the summary from (report needs the run's log/ and "
                  "config.yaml)", file=sys.stderr)
            return EXIT_USAGE
        if not (Path(d) / "summary.json").is_file():
            if not (Path(d) / "log").is_dir():
                print(f"error: {d}: not a recorded run (no summary.json or log/)", file=sys.stderr)
                return EXIT_USAGE
            if command == "compare":  # a run killed before its summary
                print(f"error: {d}: no summary.json yet (`python app.py report {d}` makes it from the log)",
                      file=sys.stderr)
                return EXIT_USAGE
    from .headless import compare, os_error_message, report  # (imports the simulator: after the usage checks)

    try:
        if command == "report":
            summary = report(Path(dirs[0]))
            print(f"{dirs[0]}: summary.json and figures written from the log "
                  f"({summary['sim_time_s']:.2f} s), {verdict(summary)}")
        else:
            print(compare(Path(dirs[0]), Path(dirs[1])))
    except (ConfigError, ValueError) as exc:
        print(f"error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # a missing file, a read-only run folder
        print(f"error: {os_error_message(exc)}", file=sys.stderr)
        return EXIT_USAGE
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in RESULTS_USAGE:
        return _results_command(argv)
    parser = make_parser()
    args = parser.parse_args(argv)
    if args.list_scenarios:
        if len(argv) > 1:
            parser.error("--list-scenarios: takes no other option")
        names = available_scenarios()
        width = max(map(len, names)) + 2
        for name in names:
            lines = textwrap.wrap(scenario_description(name), 100 - width) or [""]
            print(f"{name:<{width}}{lines[0]}".rstrip(), *(f"{'':<{width}}{line}" for line in lines[1:]), sep="\n")
        return 0
    headless_only = [flag for flag, given in (("--out", args.out is not None), ("--overwrite", args.overwrite),
                                              ("--video", args.video), ("--duration", args.duration is not None),
                                              ("--quiet", args.quiet)) if given]
    ui_only = [f"--{name}" for name in UI_DEFAULTS if getattr(args, name) is not None]
    if headless_only and not args.headless:
        parser.error(f"{', '.join(headless_only)}: for recorded runs only, add --headless (the UI ignores them)")
    if ui_only and args.headless:
        parser.error(f"{', '.join(ui_only)}: for the UI only, leave out --headless (a recorded run ignores them)")
    if args.host is not None and not args.host.strip():
        parser.error(f"--host: an empty address (this machine only: --host {UI_DEFAULTS['host']})")
    for name, default in UI_DEFAULTS.items():
        if getattr(args, name) is None:
            setattr(args, name, default)
    try:
        assignments = list(args.assignments)
        if args.duration is not None:
            assignments.append(f"duration_s={args.duration}")
        if args.seed is not None:
            assignments.append(f"seed={args.seed}")
        if args.robot is not None:
            assignments.append(f"robot={args.robot}")
        scenario = args.scenario
        if scenario is None and args.config is None:
            scenario = "stand" if args.headless else UI_DEFAULT_SCENARIO
        cfg = load_run_config(scenario, args.config, assignments)

        load_robot_config(cfg.robot)  # fail early, with one line, on an unknown robot
        if args.headless:
            if args.out is None:
                raise ConfigError("--headless needs --out DIR")
            from .headless import run_headless
            from .loop import check_against_robot
            from .robot import load_robot

            robot = load_robot(cfg.robot)
            check_against_robot(cfg, robot)  # before the output folder exists: bad input writes nothing
            from .scenarios import unrecorded_parts, unrecorded_warning

            for part in unrecorded_parts(cfg):
                print(unrecorded_warning(cfg, part), file=sys.stderr)
            out = prepare_output_dir(args.out, args.overwrite)
            try:
                summary = run_headless(cfg, out, show_progress=not args.quiet, video=args.video, robot=robot)
            except OSError as exc:  # the output could not be written, the summary neither (a full disk)
                from .headless import os_error_message

                print(f"error: {os_error_message(exc)} (the run stopped)", file=sys.stderr)
                return 1
            print(f"{out / 'summary.json'}: {summary['sim_time_s']:.2f} s simulated, "
                  f"RTF {summary['realtime_factor']:.2f}, {verdict(summary)}")
            return 0 if summary["complete"] else 1
        refuse_non_folder(args.runs, "--runs")  # else the Record button would fail
        from .ui import run_ui

        return run_ui(cfg, args.host, args.port, runs_dir=args.runs)
    except (ConfigError, OutputDirError) as exc:
        message = str(exc)
        for option, field in OPTION_FIELDS.items():  # an option's bad value named as the user typed it
            if getattr(args, option.lstrip("-")) is not None and message.startswith(f"{field}: "):
                message = f"{option} ({field}): {message[len(field) + 2:]}"
        print(f"error: {message}", file=sys.stderr)
        return EXIT_USAGE
