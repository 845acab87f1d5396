"""The ``aidnav`` command line.

```text
aidnav run SCENARIO.toml --out DIR [--set KEY=VALUE ...]
aidnav simulate SCENARIO.toml --out DIR [--format csv|hdf5] [--set KEY=VALUE ...]
aidnav allan LOG [--out DIR] [--imu KEY=VALUE ...]
aidnav studies grafarend1979 --out DIR [--no-modern]
aidnav studies vertical SCENARIO.toml --out DIR [--tau S] [--set ...]
aidnav studies outages SCENARIO.toml --out DIR [--lengths S ...] [--gap START END] [--settle S] [--tail S] [--max-gaps N] [--set ...]
aidnav studies gradiometer-class SCENARIO.toml --out DIR [--scales S ...] [--target X] [--seeds N] [--workers K] [--scheduler ADDRESS] [--set ...]
aidnav time-offset SCENARIO.toml --out DIR [--min-speed MPS] [--window S] [--search LO HI] [--set ...]
aidnav report DIR
aidnav budget SCENARIO.toml --out DIR [--estimator NAME] [--set ...]
aidnav montecarlo SCENARIO.toml --runs N --out DIR [--workers K] [--scheduler ADDRESS] [--seed S] [--set ...]
```

Each subcommand is one ``_add_<command>`` function that declares its arguments and sets its
handler; the handler takes the parsed arguments and returns the exit status. Bad input
(``aidnav.errors.AidnavError``, or an unreadable file) ends the command with exactly one
line ``aidnav: error: <message>`` on stderr and exit status 2, never a traceback. A Monte Carlo
whose runs failed in part ends with status 1; an interrupted command with 130.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from aidnav._version import __version__
from aidnav.errors import AidnavError
from aidnav.io.results import RUN_METRICS, write_json_atomic
from aidnav.io.scenario import load_scenario

EXIT_OK = 0
EXIT_ERROR = 2
EXIT_FAILED_RUNS = 1
EXIT_INTERRUPTED = 130


def _add_set_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key before validation, e.g. --set scenario.duration_s=600 "
        "--set sensors.imu.preset=navigation-grade (repeatable; the value is read as TOML, "
        "else taken as text)",
    )


def format_summary(summary: Mapping[str, Any]) -> str:
    """A short fixed-width table of the run figures of a ``summary.json`` dict."""
    runs = summary["runs"]
    width = max(len("estimator"), *(len(name) for name in runs))
    cols = [(m, max(len(m), 10)) for m in RUN_METRICS]
    lines = [
        f"scenario {summary['scenario']!r}, seed {summary['seed']}, {summary['duration_s']:g} s",
        "  ".join([f"{'estimator':<{width}}", *(f"{m:>{w}}" for m, w in cols)]),
    ]
    for name, run in runs.items():
        lines.append("  ".join([f"{name:<{width}}", *(f"{run[m]:>{w}.4g}" if m in run else f"{'-':>{w}}" for m, w in cols)]))
    lines += [f"note: {note}" for note in summary.get("notes", ())]
    return "\n".join(lines)


# --------------------------------------------------------------------------- aidnav run


def _run(args: argparse.Namespace) -> int:
    cfg = load_scenario(args.scenario, args.set)
    from aidnav.pipeline import run_scenario  # the heavy stages load only when a run is due

    summary = run_scenario(cfg, args.out)  # writes the bundle, FAILED.json if it fails
    print(f"results: {args.out}  (report: {args.out / 'report.html'})")
    print(format_summary(summary))
    return EXIT_OK


def _add_scenario_command(
    commands: argparse._SubParsersAction, name: str, handler, help: str, description: str
) -> argparse.ArgumentParser:
    """A subcommand reading ``SCENARIO.toml --out DIR [--set KEY=VALUE ...]``; returns its parser for more options."""
    p = commands.add_parser(name, help=help, description=description)
    p.add_argument("scenario", type=Path, metavar="SCENARIO.toml", help="scenario file")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder (created if missing)")
    _add_set_option(p)
    p.set_defaults(handler=handler)
    return p


def _add_run(commands: argparse._SubParsersAction) -> None:
    _add_scenario_command(
        commands,
        "run",
        _run,
        help="simulate a scenario and run its estimators",
        description="Simulate SCENARIO.toml, run every estimator of its [estimators] tables and write "
        "the results bundle (config.json, arrays/<estimator>.npz, summary.json; FAILED.json if the run fails).",
    )


# --------------------------------------------------------------------------- aidnav simulate


def _simulate(args: argparse.Namespace) -> int:
    cfg = load_scenario(args.scenario, args.set, simulate=True)  # [estimators] is not read
    from aidnav.pipeline import simulate_scenario

    written, notes = simulate_scenario(cfg, args.out, file_format=args.format)
    print(f"sensor data: {args.out}")
    for kind, path in written.items():
        print(f"  {kind:<12} {path}")
    for note in notes:
        print(f"note: {note}")
    return EXIT_OK


def _add_simulate(commands: argparse._SubParsersAction) -> None:
    p = _add_scenario_command(
        commands,
        "simulate",
        _simulate,
        help="simulate a scenario's sensors and write them as CSV files or one HDF5 file",
        description="Simulate the sensors of SCENARIO.toml and write the sensor records and the truth: with "
        "--format csv one documented CSV per record, a manifest.json and a README.txt naming every column and "
        "its unit; with --format hdf5 one DIR/sensors.h5, a group per record, units in the dataset names and "
        "attributes.",
    )
    p.add_argument(
        "--format",
        choices=("csv", "hdf5"),
        default="csv",
        help="file format (default csv); both read back bit for bit by aidnav.io.export.read_sensor_file",
    )


# --------------------------------------------------------------------------- aidnav allan


def _allan(args: argparse.Namespace) -> int:
    from aidnav.studies.allan import allan_study
    from aidnav.io.recorded import read_imu_options
    from aidnav.io.scenario import parse_assignments

    samples = read_imu_options(args.log, parse_assignments(args.imu, "--imu"))
    r = allan_study(samples, str(args.log), args.out if args.out is not None else args.log.parent)
    print(f"{args.log}: {r['duration_s']:.1f} s at {r['rate_hz']:.6g} Hz")
    print("\n".join([*(f"  {line}" for line in r["lines"]), *(f"  warning: {w}" for w in r["warnings"])]))
    print(f"  plot: {r['plot']}\n  sensor keys: {r['toml']}")
    return EXIT_OK


def _add_allan(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser(
        "allan",
        help="Allan-variance analysis of a static IMU log",
        description="Read a static IMU log (the files of `aidnav simulate`, or any CSV log through the keys of a "
        "[data.imu] table), reject it if it moves, print per axis ARW/VRW, bias instability and rate random walk, each "
        "read on its slope region with a 95 %% confidence interval (allantools' EDF) and a quality flag, draw the "
        "Allan-deviation plot with its slope guides and write a sensor TOML snippet with the same readings.",
    )
    p.add_argument("log", type=Path, metavar="LOG", help="IMU log (CSV, or HDF5 with --imu format='aidnav-hdf5')")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="output folder (default: beside the log)")
    p.add_argument(
        "--imu",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a key of a [data.imu] table, read as TOML, e.g. --imu time_column='gpst_unix_s' "
        "--imu accel_columns='[\"acc_x_g\",\"acc_y_g\",\"acc_z_g\"]' --imu accel_unit='g' --imu start_s=0 --imu end_s=30 (repeatable)",
    )
    p.set_defaults(handler=_allan)


# --------------------------------------------------------------------------- aidnav studies


def _report_line(out_dir: Path) -> str:
    """Write the report of the bundle a command has just written; its line for the console."""
    from aidnav.report import write_report

    return f"report: {write_report(out_dir)}"


def _studies_grafarend1979(args: argparse.Namespace) -> int:
    from aidnav.studies.grafarend1979 import studies_grafarend1979_command

    studies_grafarend1979_command(args.out, modern=not args.no_modern)
    print(f"study: {args.out / 'grafarend1979.json'}")
    print(_report_line(args.out))
    return EXIT_OK


def _studies_vertical(args: argparse.Namespace) -> int:
    from aidnav.studies.vertical import vertical_study

    path = vertical_study(load_scenario(args.scenario, args.set), tau_s=args.tau).write(args.out)
    print(f"study: {path}")
    print(_report_line(args.out))
    return EXIT_OK


def _studies_outages(args: argparse.Namespace) -> int:
    from aidnav.studies.outages import outages_study

    cfg = load_scenario(args.scenario, args.set)
    outages_study(cfg, args.out, lengths_s=args.lengths, progress=print, settle_s=args.settle, tail_s=args.tail, max_gaps=args.max_gaps,
                  gaps_s=None if args.gap is None else [args.gap])  # fmt: skip
    print(f"study: {args.out / 'outages.json'}")
    print(_report_line(args.out))
    return EXIT_OK


def _time_offset(args: argparse.Namespace) -> int:
    from aidnav.studies.time_offset import time_offset_study

    r = time_offset_study(load_scenario(args.scenario, args.set), min_speed_mps=args.min_speed, window_s=args.window, search_s=args.search)
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out / "time_offset.json", r)
    print(f"time offset: {args.out / 'time_offset.json'}")
    print(f"IMU-GNSS time offset left: {r['residual_s']:+.4f} +- {r['sigma_s']:.4f} s over {r['windows']} windows (course/yaw scale {r['scale']:.4f})")
    print(f"set data.imu.time_offset_s = {r['time_offset_s']:.4f}")
    return EXIT_OK


def _studies_gradiometer_class(args: argparse.Namespace) -> int:
    from aidnav.studies.gradiometer_class import RESULT_FILE, gradiometer_class_study, gradiometer_class_table

    cfg = load_scenario(args.scenario, args.set)
    report = gradiometer_class_study(cfg, args.out, scales=args.scales, target=args.target, seeds=args.seeds, workers=args.workers, scheduler=args.scheduler)
    print(gradiometer_class_table(report))
    print(f"study: {args.out / RESULT_FILE}")
    print(_report_line(args.out))
    return EXIT_OK


def _add_time_offset(commands: argparse._SubParsersAction) -> None:
    p = _add_scenario_command(
        commands,
        "time-offset",
        _time_offset,
        help="estimate the IMU-GNSS time offset of a recorded scenario",
        description="Read the [data] of SCENARIO.toml as a run does and compare the GNSS course with the IMU yaw "
        "rate over short windows: the time offset still left in the data with its sigma, and the "
        "data.imu.time_offset_s to configure. A record whose turns do not resolve the offset (a straight "
        "road) is refused. Writes DIR/time_offset.json.",
    )
    p.add_argument("--min-speed", type=float, default=3.0, metavar="MPS", help="speed above which the course is used [m/s] (default 3)")
    p.add_argument("--window", type=float, default=0.5, metavar="S", help="window length [s] (default 0.5)")
    p.add_argument("--search", type=float, nargs=2, default=[-0.5, 0.5], metavar=("LO", "HI"), help="offsets searched [s] (default -0.5 0.5)")


def _add_studies(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser(
        "studies", help="studies: the 1979 report's, reproduced and corrected; the vertical channel; fix outages; gradiometer class"
    )
    studies = p.add_subparsers(dest="study", required=True, metavar="STUDY")
    g = studies.add_parser(
        "grafarend1979",
        help="the 1979 report's Simulation I, quantization and Simulation II, in report and correct modes",
        description="Reproduce the numerical studies of Grafarend (1979) in two modes, 'report' (its own "
        "procedure, printed numbers included) and 'correct' (exact propagation with all covariances), and "
        "answer the same questions with aidnav's models; writes DIR/grafarend1979.json and the figures.",
    )
    g.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder (created if missing)")
    g.add_argument("--no-modern", action="store_true", help="skip the 1 h pipeline runs of the 'modern' part (about a minute)")
    g.set_defaults(handler=_studies_grafarend1979)
    v = _add_scenario_command(
        studies,
        "vertical",
        _studies_vertical,
        help="the vertical channel: unaided, 2nd- and 3rd-order baro loops, Kalman baro-bias filter",
        description="Drive the linear vertical error channel of SCENARIO.toml with its realised accelerometer, "
        "gravity (normal, gradiometer, true) and baro errors, for the unaided channel, second- and third-order "
        "baro loops (gains from the time constant TAU, Widnall & Sinha) and a Kalman baro-bias filter, across "
        "baro error levels; closed-loop poles and steady-state errors analytically. Writes DIR/vertical.json "
        "and DIR/vertical.png.",
    )
    v.add_argument("--tau", type=float, default=100.0, metavar="S", help="time constant of the baro loops [s] (default 100)")
    o = _add_scenario_command(
        studies,
        "outages",
        _studies_outages,
        help="fix outages: the estimators' drift in gaps of 15, 30 and 60 s, scored against the reference",
        description="Remove the position fixes of SCENARIO.toml in windows of each gap length spread over the "
        "record, run every estimator of the scenario (EKF, RTS, smoother) on what is left and score it against "
        "the reference (the truth, or the [data.reference] track): the largest horizontal error inside each gap, "
        "its median and maximum over the gaps, and how often the 3-sigma envelope covers the error. Writes "
        "DIR/outages.json.",
    )
    o.add_argument("--lengths", type=float, nargs="+", default=[15.0, 30.0, 60.0], metavar="S", help="gap lengths [s] (default 15 30 60)")
    o.add_argument("--settle", type=float, default=60.0, metavar="S", help="fixes kept from the start before the first gap [s] (default 60)")
    o.add_argument("--tail", type=float, default=20.0, metavar="S", help="fixes kept after the last gap [s] (default 20)")
    o.add_argument("--max-gaps", type=int, default=8, metavar="N", help="gaps per length at most (default 8)")
    o.add_argument("--gap", type=float, nargs=2, metavar=("START", "END"), help="one chosen gap [s from the first IMU sample] instead of --lengths")
    c = _add_scenario_command(
        studies,
        "gradiometer-class",
        _studies_gradiometer_class,
        help="gradiometer class: the gradiometer errors at which gradiometer gravity beats normal gravity by a factor",
        description="Run SCENARIO.toml with a perfect IMU and its EKFs starting from the truth, every error term of "
        "its gradiometer multiplied by each scale S (and, at S = 1, each group of terms alone: noise, bias, "
        "calibration), on a local dask cluster or the scheduler at ADDRESS; compare the position RMS of the EKF with "
        "normal gravity and the one with gradiometer gravity, and find the scale at which their ratio reaches X. "
        "Writes DIR/gradiometer_class.json, DIR/gradiometer_class.png and DIR/runs/<run>/, and prints the table.",
    )
    c.add_argument("--scales", type=float, nargs="+", default=[1.0, 0.3, 0.1, 0.03, 0.0], metavar="S", help="factors of the gradiometer error terms, >= 0 (default 1 0.3 0.1 0.03 0; 1 is always run)")
    c.add_argument("--target", type=float, default=5.0, metavar="X", help="ratio normal / gradiometer 3-D position RMS asked for, > 1 (default 5)")
    c.add_argument("--seeds", type=int, default=1, metavar="N", help="seeds per configuration, the scenario's first (default 1)")
    c.add_argument("--workers", type=int, default=None, metavar="K", help="local worker processes (default: one per core)")
    c.add_argument("--scheduler", default=None, metavar="ADDRESS", help="address of a running dask scheduler, e.g. tcp://127.0.0.1:8786")


# --------------------------------------------------------------------------- aidnav report


def _report(args: argparse.Namespace) -> int:
    from aidnav.report import write_report

    print(f"report: {write_report(args.dir)}")
    return EXIT_OK


def _add_report(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser(
        "report",
        help="(re)draw the figures and report.html of a results folder: a run, a Monte Carlo or a study",
        description="Read the results folder DIR of a finished run, Monte Carlo or study and write DIR/figures/*.png "
        "and the self-contained DIR/report.html (every command does this already).",
    )
    p.add_argument("dir", type=Path, metavar="DIR", help="results folder of a finished run, Monte Carlo or study")
    p.set_defaults(handler=_report)


# --------------------------------------------------------------------------- aidnav montecarlo


def _montecarlo(args: argparse.Namespace) -> int:
    from aidnav.studies.montecarlo import montecarlo_study

    cfg = load_scenario(args.scenario, args.set)
    result = montecarlo_study(cfg, args.runs, args.out, workers=args.workers, scheduler=args.scheduler, base_seed=args.seed)
    failed = len(result["failures"])
    print(f"monte carlo: {args.out / 'montecarlo.json'} ({args.runs - failed} runs ok, {failed} failed)")
    print(_report_line(args.out))
    return EXIT_OK if failed == 0 else EXIT_FAILED_RUNS


def _add_montecarlo(commands: argparse._SubParsersAction) -> None:
    p = _add_scenario_command(
        commands,
        "montecarlo",
        _montecarlo,
        help="run a scenario over many seeds on a dask cluster and aggregate the statistics",
        description="Run SCENARIO.toml RUNS times with seeds derived from its seed (the same seed gives the "
        "same numbers whatever the worker count), on a local dask cluster or the scheduler at ADDRESS, and "
        "write DIR/montecarlo.json (RMS, NEES and NIS statistics per estimator) and DIR/runs/<k>/.",
    )
    p.add_argument("--runs", type=int, required=True, metavar="N", help="number of runs")
    p.add_argument("--workers", type=int, default=None, metavar="K", help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="address of a running dask scheduler, e.g. tcp://127.0.0.1:8786")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="base seed (default: the scenario's)")


# --------------------------------------------------------------------------- aidnav budget


def _budget(args: argparse.Namespace) -> int:
    from aidnav.studies.budget import budget_study, budget_table

    result = budget_study(load_scenario(args.scenario, args.set), estimator=args.estimator)
    path = result.write(args.out)
    print(budget_table(result.document))
    print(f"budget: {path}")
    print(_report_line(args.out))
    return EXIT_OK


def _add_budget(commands: argparse._SubParsersAction) -> None:
    p = _add_scenario_command(
        commands,
        "budget",
        _budget,
        help="error budget of an EKF: its covariance split by error source",
        description="Propagate the covariance of an EKF of SCENARIO.toml along the true trajectory, with the "
        "filter's gains, once for every error source alone (initial uncertainty per block, process noise per "
        "sensor, measurement noise per aid); the contributions add up to the total (checked). Writes "
        "DIR/budget.json and DIR/budget.png and prints the table.",
    )
    p.add_argument("--estimator", default=None, metavar="NAME", help="EKF estimator of the scenario (default: the first)")


_COMMANDS = (_add_run, _add_simulate, _add_allan, _add_time_offset, _add_studies, _add_report, _add_montecarlo, _add_budget)
"""One entry per subcommand: a function adding its parser to the subparsers."""


# --------------------------------------------------------------------------- entry point


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="aidnav", description="Gravity-aware aided inertial navigation: simulation, estimation, analysis."
    )
    parser.add_argument("--version", action="version", version=f"aidnav {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in _COMMANDS:
        add(commands)
    return parser


def _quiet_libraries() -> None:
    """Keep dask's chatter off stderr: its notes on a busy dashboard port, on workers it stops
    and on their heartbeats failing while the cluster shuts down are not the user's concern (a
    run that fails reaches the command through its future). The environment variable reaches
    the worker processes, the logger level and the warning filter this one."""
    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "critical")
    os.environ.setdefault("PYTHONWARNINGS", "ignore:Port:UserWarning")  # the workers' dashboards
    logging.getLogger("distributed").setLevel(logging.CRITICAL)
    warnings.filterwarnings("ignore", message=r"Port \d+ is already in use", category=UserWarning)


def _os_error_line(exc: OSError) -> str:
    """The one-line message of a file that could not be read or written."""
    if exc.filename is None:
        return str(exc)
    if isinstance(exc, IsADirectoryError):
        return f"{exc.filename}: expected a file, got a directory"
    if isinstance(exc, FileNotFoundError):
        return f"{exc.filename}: expected an existing file, got nothing"
    return f"{exc.filename}: expected a readable and writable path, got {exc.strerror or exc}"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``aidnav`` command and return its exit status.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name; ``sys.argv[1:]`` if None.

    Returns
    -------
    int
        0 on success; 1 when some runs of a Monte Carlo failed (the others are aggregated, the
        failures listed in ``montecarlo.json``); 2 on bad input or a failed run (one
        ``aidnav: error:`` line on stderr); 130 when interrupted.
    """
    parser = build_parser()
    _quiet_libraries()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error argparse has printed
        return exc.code if isinstance(exc.code, int) else EXIT_ERROR
    try:
        return args.handler(args)
    except AidnavError as exc:
        print(f"aidnav: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except OSError as exc:
        print(f"aidnav: error: {_os_error_line(exc)}", file=sys.stderr)
        return EXIT_ERROR
    except MemoryError as exc:  # the up-front checks missed a size: still one line
        print(f"aidnav: error: expected input whose arrays fit in memory, got {exc or 'an allocation that failed'}", file=sys.stderr)
        return EXIT_ERROR
    except RecursionError:
        print("aidnav: error: expected input of reasonable nesting depth, got one too deep to process", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("aidnav: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
