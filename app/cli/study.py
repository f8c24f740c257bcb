"""`semg study`: the operator study in simulation.

    semg study --worlds N --seed S [--conditions direct,ntbug1,ntbug2] [--scenarios FILE...]
               [--jobs K] [--executor local|dask:ADDRESS] --out DIR [--json] [--resume]

N generated worlds (`app.study.worlds`), each run under every condition with the same
simulator and operator seeds (`app.study.runner`), or, with --scenarios, the given scenario
files (each needs a [task]; the simulated operator replaces their [[operator]] script; --worlds
then repeats each file N times with other operator seeds, default once). Writes to DIR:
`runs.csv` (a row per run), `study.md` (tables and what they say), `study.json` (the --json
object), `success_vs_density.png`, `time_cdf.png`, `examples.png`. With --json one object on
stdout: {"seed", "worlds", "wall_s", "conditions": {NAME: {...}}, "paired": {...}}; apart from
wall_s it is the same for a seed whatever --jobs and --executor. A progress bar on stderr.

Every finished world is kept in `DIR/checkpoint.jsonl` as it finishes (`app.study.checkpoint`);
Ctrl-C or SIGTERM ends the study with one line and exit 130, and `--resume` runs only the worlds
not kept, to the same outputs; the file is deleted once they are written.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import platform
import shlex
import sys
import time
from collections.abc import Sequence
from dataclasses import fields, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

from app.config import Config, load_config
from app.errors import UserError
from app.scenario import load_scenario
from app.study import checkpoint, report
from app.study.conditions import DEFAULT_CONDITIONS, parse_conditions
from app.study.executor import Executor, Payload, run_all
from app.study.runner import (
    StudyAssets,
    StudyTask,
    WorldRuns,
    default_emg_dir,
    load_assets,
)
from app.study.stats import condition_summary, extra_summary, paired_summary
from app.study.worlds import WorldParams
from hardware.emulation import StopSignals

DEFAULT_WORLDS = 100


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "study",
        help="the operator study: generated worlds x conditions with a simulated operator",
        description="Run the operator study in simulation: generated worlds (or scenario files "
        "with a [task]) under each condition, driven by a simulated operator through the real "
        "classifier; tables, figures and a JSON summary.",
    )
    p.add_argument(
        "--worlds",
        type=int,
        default=None,
        help=f"number of generated worlds (default {DEFAULT_WORLDS}); with --scenarios, runs "
        "per file (default 1)",
    )
    p.add_argument("--seed", type=int, default=0, help="fixes every world, run and operator")
    p.add_argument(
        "--conditions",
        default=",".join(DEFAULT_CONDITIONS),
        help="comma-separated: direct, ntbug1, ntbug2, or variants such as ntbug2-literal, "
        "ntbug1-right (default %(default)s)",
    )
    p.add_argument(
        "--scenarios", nargs="+", default=None, metavar="FILE", help="scenario files with a task"
    )
    p.add_argument("--jobs", type=int, default=None, help="local worker processes (default: cores)")
    p.add_argument(
        "--executor",
        default="local",
        help="local (a process pool) or dask:ADDRESS (an existing Dask scheduler)",
    )
    p.add_argument("--out", default=None, help="output folder (required)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--config", default=None, help="config TOML file ([operator], [planner], ...)")
    p.add_argument(
        "--emg-data",
        default=None,
        metavar="DIR",
        help="class folders of real recordings (default: shared/data/emg/one-subject-myo)",
    )
    p.add_argument(
        "--no-error-model",
        action="store_true",
        help="gestures arrive exactly after the reaction time (no classifier)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help=f"continue the interrupted study kept in OUT/{checkpoint.FILE_NAME} (its finished "
        "worlds are not run again; without a checkpoint: a fresh start)",
    )
    p.add_argument("--examples", type=int, default=8, help="worlds in examples.png (default 8)")
    p.add_argument(
        "--world-length",
        type=float,
        default=WorldParams().length_m,
        metavar="M",
        help="how far ahead the goal of a generated world lies (default %(default)s m)",
    )
    p.set_defaults(func=run)


class StudyProgress:
    """Runs done, elapsed and ETA on stderr: one updating line on a terminal, otherwise a line
    every few seconds and at the end."""

    def __init__(self, total_runs: int, *, done: int = 0, stream: IO[str] | None = None) -> None:
        self.total = total_runs
        self.done = done
        self._start = done
        self.stream = stream if stream is not None else sys.stderr
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._t0 = time.perf_counter()
        self._last_print = -1e9

    def add(self, runs: int) -> None:
        self.done += runs
        now = time.perf_counter()
        elapsed = now - self._t0
        finished = self.done >= self.total
        if not self._tty and not finished and now - self._last_print < 5.0:
            return
        self._last_print = now
        new = self.done - self._start
        eta = elapsed / new * (self.total - self.done) if new else 0.0
        width = 28
        filled = round(width * self.done / self.total) if self.total else width
        line = (
            f"[{'#' * filled}{'-' * (width - filled)}] {self.done}/{self.total} runs "
            f"{elapsed:5.0f} s, ETA {eta:4.0f} s"
        )
        if self._tty:
            self.stream.write("\r" + line + ("\n" if finished else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


def summarize(
    worlds: Sequence[WorldRuns], conditions: Sequence[str], *, seed: int, wall_s: float
) -> dict[str, Any]:
    rows = [r for w in worlds for r in w.rows]
    by = {c: [r for r in rows if r["condition"] == c] for c in conditions}
    paired = {
        f"{b} vs {a}": paired_summary(by[a], by[b])
        for a, b in itertools.combinations(conditions, 2)
    }
    return {
        "seed": seed,
        "worlds": len(worlds),
        "wall_s": wall_s,
        "conditions": {c: condition_summary(by[c]) for c in conditions},
        "paired": paired,
    }


def _tasks(args: argparse.Namespace, params: WorldParams) -> list[StudyTask]:
    if args.scenarios:
        reps = args.worlds if args.worlds is not None else 1
        if reps < 1:
            raise UserError(f"study: --worlds expects 1 or more, got {reps}")
        scenarios = [load_scenario(Path(f)) for f in args.scenarios]
        for sc in scenarios:
            if sc.task is None:
                raise UserError(f"{sc.source}: task: the study needs a [task] table with a goal")
        n = len(scenarios)
        return [
            StudyTask(args.seed, rep * n + i, params, scenario=sc)
            for rep in range(reps)
            for i, sc in enumerate(scenarios)
        ]
    count = args.worlds if args.worlds is not None else DEFAULT_WORLDS
    if count < 1:
        raise UserError(f"study: --worlds expects 1 or more, got {count}")
    return [StudyTask(args.seed, i, params) for i in range(count)]


def run(args: argparse.Namespace) -> int:
    if not args.out:
        raise UserError("study: give the output folder with --out DIR")
    if args.examples < 0:
        raise UserError(f"study: --examples expects 0 or more, got {args.examples}")
    config = load_config(args.config)
    if args.no_error_model:
        config = replace(config, operator=replace(config.operator, error_model=False))
    conditions = parse_conditions(args.conditions)
    executor = Executor.parse(args.executor, args.jobs)
    try:
        params = WorldParams(
            length_m=args.world_length, safe_distance_m=config.planner.safe_distance_m
        )
    except ValueError as err:
        raise UserError(f"study: --world-length: {err}") from None
    tasks = _tasks(args, params)
    out_dir = Path(args.out)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"{out_dir}: cannot create the output folder: {err.strerror}") from None
    emg_dir = Path(args.emg_data) if args.emg_data else default_emg_dir()
    assets = load_assets(emg_dir, error_model=config.operator.error_model)
    names = [c.name for c in conditions]
    print(
        f"semg study: {len(tasks)} worlds x {len(names)} conditions ({', '.join(names)}), "
        f"seed {args.seed}, on {executor.describe()}",
        file=sys.stderr,
    )
    settings = _settings(args, config, params, tasks, names, assets)
    ckpt = out_dir / checkpoint.FILE_NAME
    earlier = checkpoint.Resumed({}, 0.0, 0)
    resuming = ckpt.exists()
    if resuming:
        if not args.resume:
            raise UserError(
                f"{ckpt}: an interrupted study is kept here; add --resume to run the rest, or "
                f"delete the file to start over"
            )
        earlier = checkpoint.load(ckpt, settings)
    finished = {t.index: earlier.worlds[t.index] for t in tasks if t.index in earlier.worlds}
    remaining = [t for t in tasks if t.index not in finished]
    if finished:
        print(
            f"semg study: resuming: {len(finished)} of {len(tasks)} worlds finished before "
            f"({earlier.wall_s:.0f} s), {len(remaining)} to run",
            file=sys.stderr,
        )
    writer = checkpoint.Writer(ckpt, settings, append=resuming)
    progress = StudyProgress(len(tasks) * len(names), done=len(finished) * len(names))

    def record(task: StudyTask, result: WorldRuns) -> None:
        writer.add(task.index, result)
        finished[task.index] = result
        progress.add(len(result.rows))

    t0 = time.perf_counter()
    try:
        # SIGINT and SIGTERM raise KeyboardInterrupt here (also in a study a shell started in
        # the background, which would ignore SIGINT): either ends as below
        with StopSignals(interrupt=True):
            run_all(remaining, Payload(config, conditions, assets), executor, on_done=record)
    except BaseException as err:
        with contextlib.suppress(UserError):  # the first error is the one to report
            writer.end_session(time.perf_counter() - t0)
        if not finished:
            ckpt.unlink(missing_ok=True)
        if isinstance(err, KeyboardInterrupt):
            kept = f"they are kept in {ckpt}" if finished else "nothing to keep"
            raise UserError(
                f"study: interrupted after {len(finished)} of {len(tasks)} worlds; {kept}: the "
                f"same command with --resume runs the rest",
                exit_code=130,
            ) from None
        raise
    session_s = time.perf_counter() - t0
    writer.end_session(session_s)
    wall_s = earlier.wall_s + session_s
    worlds = [finished[t.index] for t in tasks]
    summary = summarize(worlds, names, seed=args.seed, wall_s=wall_s)
    rows = [r for w in worlds for r in w.rows]
    extra = {c: extra_summary([r for r in rows if r["condition"] == c]) for c in names}
    header = [
        f"`{_command_line()}`",
        "",
        f"- date: {datetime.now(UTC).strftime('%Y-%m-%d %H:%M UTC')}; machine: "
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
        f"ran on {executor.describe()}; wall time {wall_s:.0f} s"
        + (f" over {earlier.sessions + 1} sessions (resumed)" if earlier.sessions else ""),
        f"- {len(tasks)} {'scenario runs' if args.scenarios else 'generated worlds'}, seed "
        f"{args.seed}; l_safe {config.planner.safe_distance_m} m; operator: "
        + ", ".join(f"{k} {v}" for k, v in _operator_items(config.operator)),
    ]
    report.write_runs_csv(rows, out_dir / "runs.csv")
    report.write_markdown(
        out_dir / "study.md", summary=summary, extra=extra, rows=rows, header=header
    )
    report.plot_success_vs_density(rows, names, out_dir / "success_vs_density.png")
    report.plot_time_cdf(rows, names, out_dir / "time_cdf.png")
    report.plot_examples(
        report.pick_examples(worlds, count=args.examples), names, out_dir / "examples.png"
    )
    (out_dir / "study.json").write_text(json.dumps(summary, indent=1) + "\n")
    ckpt.unlink()  # every output is written: nothing left to resume
    if args.json:
        print(json.dumps(summary))
    else:
        print(out_dir / "study.md")
        print(out_dir / "runs.csv")
    return 0


def _settings(
    args: argparse.Namespace,
    config: Config,
    params: WorldParams,
    tasks: Sequence[StudyTask],
    names: Sequence[str],
    assets: StudyAssets,
) -> dict[str, Any]:
    """Everything a world's result depends on, as the checkpoint compares it."""
    scenarios = [
        [str(Path(f).resolve()), checkpoint.file_digest(Path(f))] for f in args.scenarios or ()
    ]
    files = [*assets.training_files, *assets.segment_files]
    return {
        "seed": args.seed,
        "worlds": len(tasks),
        "world_params": repr(params),
        "scenarios": scenarios,
        "conditions": list(names),
        "config": checkpoint.text_digest(repr(config)),
        "recordings": checkpoint.text_digest(
            "\n".join(f"{Path(f).resolve()} {Path(f).stat().st_size}" for f in files)
        ),
        "code": checkpoint.source_digest(),
    }


def _operator_items(op: Any) -> list[tuple[str, Any]]:
    return [(f.name, getattr(op, f.name)) for f in fields(op)]


def _command_line() -> str:
    return "semg " + " ".join(shlex.quote(a) for a in sys.argv[1:])
