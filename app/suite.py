"""The suite (`semg run --suite`): the project's reproduction of the paper's Sec. V.

Every scenario runs with both planners (NT-Bug1, NT-Bug2) and both variants (literal, robust)
on the simulator, same seed (`selected_combinations` restricts the set). Written to the output
folder:

- `suite.md`: one comparison table (a row per run) and, per scenario, links to the figures;
- `suite.csv`: the same rows with every metric of `semg run --json`;
- `<scenario>/<planner>-<variant>/`: the paper's Fig. 10-12 panels of each run (`app.figures`);
- `<scenario>/compare_paths.png`: the paths on one map (the paper's Figs 10 vs 11), and
  `<scenario>/compare_a_map.png`: NT-Bug1 and NT-Bug2 (robust) side by side (or the runs
  made, when restricted);
- with `--record-runs`, `<scenario>/<planner>-<variant>.mcap` (replayable recordings).

`Progress` is the progress bar (on stderr by default; a line per run when the stream is not a
terminal).
"""

from __future__ import annotations

import concurrent.futures
import csv
import multiprocessing
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from app.config import Config
from app.figures import Series, write_figures
from app.recording.writer import McapRecorder
from app.report import paths_overlay, side_by_side, table_cell
from app.run import scenario_config, simulate
from app.scenario import Scenario, to_world
from core.ntbug import Planner, Variant

COMBINATIONS: tuple[tuple[Planner, Variant], ...] = tuple(
    (p, v) for p in (Planner.NTBUG1, Planner.NTBUG2) for v in (Variant.LITERAL, Variant.ROBUST)
)


def selected_combinations(
    planner: str | None = None, variant: str | None = None
) -> list[tuple[Planner, Variant]]:
    """The (planner, variant) pairs to run: all four, or those matching `semg run --planner` /
    `--variant` when given."""
    return [
        (p, v)
        for p, v in COMBINATIONS
        if (planner is None or p.value == planner) and (variant is None or v.value == variant)
    ]


TABLE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("collided", "collided"),
    ("min_clearance_m", "min clearance (m)"),
    ("path_length_m", "path (m)"),
    ("avoidance_path_m", "avoidance path (m)"),
    ("progress_m", "progress (m)"),
    ("tracking_error_max_m", "track err max (m)"),
    ("tracking_error_rms_m", "track err rms (m)"),
    ("pattern_switches", "pattern switches"),
    ("direction_switches", "direction switches"),
    ("returned_to_line", "back on line"),
    ("final_line_offset_m", "final d (m)"),
    ("mpc_failures", "MPC failures"),
    ("safety_stop_ticks", "safety stop ticks"),
)
"""(metric key, column title) of the markdown table, in order."""


class Progress:
    """A one-line progress bar on a terminal, a line per step otherwise."""

    def __init__(self, total: int, *, stream: IO[str] | None = None, width: int = 28) -> None:
        self.total = total
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.done = 0
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._t0 = time.perf_counter()

    def step(self, label: str) -> None:
        """Report that the next step (label) is starting."""
        self._show(f"{label} ...")

    def finish_step(self, label: str) -> None:
        self.done += 1
        self._show(label)
        if self._tty and self.done == self.total:
            self.stream.write("\n")
            self.stream.flush()

    def _show(self, label: str) -> None:
        filled = round(self.width * self.done / self.total) if self.total else self.width
        bar = "#" * filled + "-" * (self.width - filled)
        elapsed = time.perf_counter() - self._t0
        line = f"[{bar}] {self.done}/{self.total} {elapsed:5.0f} s  {label}"
        if self._tty:
            self.stream.write("\r" + line[:120].ljust(120))
        elif not label.endswith("..."):
            self.stream.write(line + "\n")
        self.stream.flush()


@dataclass
class SuiteRun:
    scenario: str
    planner: Planner
    variant: Variant
    summary: dict[str, Any]
    figures_dir: Path
    recording: Path | None


def _run_dir(planner: Planner, variant: Variant) -> str:
    return f"{planner.value}-{variant.value}"


def suite_markdown(runs: list[SuiteRun], out_dir: Path, *, seed: int) -> str:
    """The comparison table and the figure links, relative to out_dir."""
    lines = [
        "# Simulated reproduction of the experiments (Kong et al. 2020, Sec. V)",
        "",
        f"Every scenario with NT-Bug1 and NT-Bug2, each in its literal and robust variant "
        f"(seed {seed}). Metrics as `semg run --json`; figures are the paper's Fig. 10-12 panels.",
        "",
        "| scenario | planner | variant | " + " | ".join(t for _, t in TABLE_COLUMNS) + " |",
        "|---|---|---|" + "---|" * len(TABLE_COLUMNS),
    ]
    for r in runs:
        cells = [table_cell(r.summary.get(key), ".3g") for key, _ in TABLE_COLUMNS]
        lines.append(
            f"| {r.scenario} | {r.planner.value} | {r.variant.value} | " + " | ".join(cells) + " |"
        )
    lines += ["", "## Figures", ""]
    for scenario in dict.fromkeys(r.scenario for r in runs):
        lines.append(f"### {scenario}")
        lines.append("")
        lines.append(f"![paths]({scenario}/compare_paths.png)")
        lines.append("")
        links = [
            f"[{r.planner.value} {r.variant.value}]"
            f"({r.figures_dir.relative_to(out_dir)}/overview.png)"
            for r in runs
            if r.scenario == scenario
        ]
        lines.append("Panels: " + ", ".join(links))
        lines.append("")
    return "\n".join(lines)


def write_suite_csv(runs: list[SuiteRun], path: Path) -> None:
    keys: list[str] = []
    for r in runs:
        keys += [k for k in r.summary if k not in keys]
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(keys)
        for r in runs:
            writer.writerow(["" if r.summary.get(k) is None else r.summary.get(k) for k in keys])


def run_one(
    scenario: Scenario,
    *,
    base: Config,
    planner: Planner,
    variant: Variant,
    seed: int,
    out_dir: Path,
    record: bool,
) -> tuple[SuiteRun, Series]:
    config = scenario_config(base, scenario, planner=planner, variant=variant)
    run_dir = out_dir / scenario.name / _run_dir(planner, variant)
    recording = out_dir / scenario.name / f"{_run_dir(planner, variant)}.mcap" if record else None
    run_dir.mkdir(parents=True, exist_ok=True)
    recorder = McapRecorder(recording) if recording is not None else None
    result = simulate(scenario, config=config, seed=seed, keep_records=True, recorder=recorder)
    series = Series.from_records(result.records)
    polygons = to_world(scenario).polygons_at(scenario.duration_s)
    write_figures(
        run_dir,
        series,
        polygons=polygons,
        title=f"{scenario.name} - {planner.value} {variant.value}",
    )
    run = SuiteRun(scenario.name, planner, variant, result.summary, run_dir, recording)
    return run, series


def default_jobs() -> int:
    """Worker processes when none are asked for: the number of cores, at most 8."""
    return max(1, min(os.cpu_count() or 1, 8))


def _job(
    item: tuple[Scenario, Config, Planner, Variant, int, Path, bool],
) -> tuple[SuiteRun, Series]:
    scenario, base, planner, variant, seed, out_dir, record = item
    return run_one(
        scenario,
        base=base,
        planner=planner,
        variant=variant,
        seed=seed,
        out_dir=out_dir,
        record=record,
    )


def _run_all(
    scenarios: list[Scenario],
    combos: list[tuple[Planner, Variant]],
    *,
    base: Config,
    seed: int,
    out_dir: Path,
    record: bool,
    jobs: int,
    progress: Progress,
) -> dict[tuple[str, Planner, Variant], tuple[SuiteRun, Series]]:
    """Every run, in `jobs` worker processes (1: in this process). Each run is independent and
    seeded, so the results do not depend on the number of jobs."""
    items = [(sc, base, p, v, seed, out_dir, record) for sc in scenarios for p, v in combos]
    done: dict[tuple[str, Planner, Variant], tuple[SuiteRun, Series]] = {}

    def label(item: tuple[Scenario, Config, Planner, Variant, int, Path, bool]) -> str:
        return f"{item[0].name} {item[2].value} {item[3].value}"

    if jobs == 1 or len(items) == 1:
        for item in items:
            progress.step(label(item))
            done[(item[0].name, item[2], item[3])] = _job(item)
            progress.finish_step(label(item))
        return done
    ctx = multiprocessing.get_context("spawn")  # no state of the parent leaks into a run
    with concurrent.futures.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        futures = {pool.submit(_job, item): item for item in items}
        for future in concurrent.futures.as_completed(futures):
            item = futures[future]
            done[(item[0].name, item[2], item[3])] = future.result()
            progress.finish_step(label(item))
    return done


def run_suite(
    scenarios: Sequence[Scenario],
    combos: Sequence[tuple[Planner, Variant]],
    *,
    base: Config,
    seed: int,
    out_dir: Path,
    record: bool,
    jobs: int,
    progress: Progress | None = None,
) -> list[SuiteRun]:
    """Every run, the comparison figures, suite.md and suite.csv in out_dir (see the module
    docstring); `jobs` worker processes. Returns the runs in table order."""
    if progress is None:
        progress = Progress(len(scenarios) * len(combos))
    done = _run_all(
        list(scenarios),
        list(combos),
        base=base,
        seed=seed,
        out_dir=out_dir,
        record=record,
        jobs=jobs,
        progress=progress,
    )
    runs: list[SuiteRun] = []
    for scenario in scenarios:
        series: dict[tuple[Planner, Variant], Series] = {}
        for planner, variant in combos:
            run, s = done[(scenario.name, planner, variant)]
            runs.append(run)
            series[(planner, variant)] = s
        polygons = to_world(scenario).polygons_at(scenario.duration_s)
        labels = [f"{p.value} {v.value}" for p, v in combos]
        paths_overlay(
            [series[c] for c in combos],
            labels,
            polygons,
            out_dir / scenario.name / "compare_paths.png",
        )
        pair = [(Planner.NTBUG1, Variant.ROBUST), (Planner.NTBUG2, Variant.ROBUST)]
        if not all(c in series for c in pair):
            pair = list(combos)
        side_by_side(
            [out_dir / scenario.name / _run_dir(p, v) / "a_map.png" for p, v in pair],
            [f"{p.value} {v.value}" for p, v in pair],
            out_dir / scenario.name / "compare_a_map.png",
        )
    (out_dir / "suite.md").write_text(suite_markdown(runs, out_dir, seed=seed))
    write_suite_csv(runs, out_dir / "suite.csv")
    return runs
