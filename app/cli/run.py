"""`semg run SCENARIO` and `semg run --suite [SCENARIO...] --out DIR`.

One run: the whole control chain on the built-in simulator, faster than real time (app.run);
the summary as a table or one JSON object, optionally a CSV of the ticks, the paper's figure
panels and a recording. The suite: every scenario with both planners and both variants
(app.suite).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from app.config import load_config
from app.errors import UserError
from app.figures import Series, write_figures
from app.recording.writer import McapRecorder
from app.run import scenario_config, simulate, write_tick_csv
from app.scenario import builtin_scenarios, load_scenario
from app.suite import Progress, default_jobs, run_suite, selected_combinations
from core.ntbug import Planner, Variant


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "run",
        help="run a scenario headless on the built-in simulator",
        description="Run a scenario headless and faster than real time on the built-in "
        "simulator. Real devices run in real time and go through `semg console --emg/--gestures "
        "myo:PORT --lidar rplidar:PORT --base roboclaw:PORT`.",
    )
    p.add_argument(
        "scenario", nargs="?", default=None, help="a built-in scenario name or a TOML file"
    )
    p.add_argument("--planner", choices=[m.value for m in Planner], default=None)
    p.add_argument("--variant", choices=[m.value for m in Variant], default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", default=None, help="config TOML file")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--csv", default=None, help="write one row per tick to this CSV file")
    p.add_argument("--figures", default=None, help="write the paper's figure panels here")
    p.add_argument(
        "--record",
        default=None,
        metavar="FILE.mcap",
        help="record every raw input and decision to this MCAP file (semg replay / report)",
    )
    add_suite_arguments(p)
    p.set_defaults(func=run)


def add_suite_arguments(parser: argparse.ArgumentParser) -> None:
    """The suite's options on `semg run`'s parser."""
    parser.add_argument(
        "--suite",
        nargs="*",
        metavar="SCENARIO",
        default=None,
        help="run these scenarios (default: every built-in one) with both planners and both "
        "variants; needs --out",
    )
    parser.add_argument("--out", default=None, help="with --suite: the output folder")
    parser.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="with --suite: runs in parallel (default: the number of cores, at most 8)",
    )
    parser.add_argument(
        "--record-runs",
        action="store_true",
        help="with --suite: also record every run (OUT/<scenario>/<planner>-<variant>.mcap)",
    )


def _print_summary(s: dict[str, Any]) -> None:
    width = max(len(k) for k in s)
    for key, value in s.items():
        shown = f"{value:.4g}" if isinstance(value, float) else value
        print(f"{key:<{width}}  {shown}")


def run(args: argparse.Namespace) -> int:
    if args.suite is not None:
        if args.scenario is not None:
            args.suite = [args.scenario, *args.suite]
        if args.record or args.csv or args.figures:
            raise UserError("run --suite: --record, --csv and --figures are per run; use --out")
        return run_suite_command(args)
    if args.scenario is None:
        raise UserError("run: expected a scenario name or file (or --suite)")
    if args.out or args.record_runs:
        raise UserError("run: --out and --record-runs go with --suite")
    scenario = load_scenario(args.scenario)
    config = scenario_config(
        load_config(args.config),
        scenario,
        planner=Planner(args.planner) if args.planner else None,
        variant=Variant(args.variant) if args.variant else None,
    )
    print(
        f"semg run: {scenario.name} ({config.planner.planner.value}, "
        f"{config.planner.variant.value}, seed {args.seed})",
        file=sys.stderr,
    )
    recorder = McapRecorder(Path(args.record)) if args.record else None
    result = simulate(
        scenario,
        config=config,
        seed=args.seed,
        keep_records=bool(args.csv or args.figures),
        recorder=recorder,
    )
    if args.csv:
        write_tick_csv(Path(args.csv), result.records)
    if args.figures:
        write_figures(
            Path(args.figures),
            Series.from_records(result.records),
            polygons=result.polygons,
            title=f"{scenario.name} - {config.planner.planner.value}",
        )
    if args.json:
        print(json.dumps(result.summary))
    else:
        _print_summary(result.summary)
    return 0


def _jobs(requested: int | None) -> int:
    if requested is None:
        return default_jobs()
    if requested < 1:
        raise UserError(f"run --suite: --jobs expects 1 or more, got {requested}")
    return requested


def run_suite_command(args: argparse.Namespace) -> int:
    """`semg run --suite` (see app.suite). Returns the exit code."""
    if not args.out:
        raise UserError("run --suite: give the output folder with --out DIR")
    names = list(args.suite) if args.suite else builtin_scenarios()
    scenarios = [load_scenario(n) for n in names]
    base = load_config(args.config)
    out_dir = Path(args.out)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"{out_dir}: cannot create the output folder: {err.strerror}") from None
    combos = selected_combinations(args.planner, args.variant)
    jobs = _jobs(args.jobs)
    run_suite(
        scenarios,
        combos,
        base=base,
        seed=args.seed,
        out_dir=out_dir,
        record=args.record_runs,
        jobs=jobs,
        progress=Progress(len(scenarios) * len(combos)),
    )
    print(out_dir / "suite.md")
    print(out_dir / "suite.csv")
    return 0
