"""Reports (`semg report`): the paper's Fig. 10-12 panels and a metrics summary from recordings.

`write_report` (`semg report FILE.mcap --out DIR`) writes DIR/a_map.png .. g_vy.png and
overview.png (`app.figures`) and DIR/summary.md (the run and its metrics table). The map shows
the scenario's obstacles for simulator recordings, otherwise every cell the recorded costmaps
held lethal (merged into row runs).

`write_comparison` (`semg report --compare A.mcap B.mcap --out DIR`) puts two runs side by
side, as the paper does for NT-Bug1 and NT-Bug2 (Figs 10 and 11): each run's panels in
DIR/<label>/, the pairs of panels in DIR/compare_<panel>.png, both paths on one map in
DIR/compare_paths.png, and one summary.md with a column per run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from app.errors import UserError
from app.figures import PANELS, Series, write_figures
from app.metrics import MetricsAccumulator
from app.recording.codec import GridFrame
from app.recording.reader import Recording
from core.costmap import Cost


def series_from_recording(recording: Recording) -> Series:
    """The figure columns of a recording (one row per complete tick)."""
    return Series.from_records(recording.records)


def recording_metrics(recording: Recording) -> dict[str, Any]:
    """The `semg run` metrics of the recorded ticks (true clearance where it was recorded)."""
    acc = MetricsAccumulator()
    for rec, clearance in zip(recording.records, recording.clearance_m, strict=True):
        acc.add(rec, clearance_m=clearance)
    return acc.summary()


def lethal_cells_polygons(grids: Sequence[GridFrame]) -> list[NDArray[np.float64]]:
    """Every cell lethal in any recorded costmap, as (4, 2) rectangles of row runs (world m)."""
    if not grids:
        return []
    res = grids[0].resolution_m
    cells: set[tuple[int, int]] = set()
    for g in grids:
        gx0 = round(g.origin_xy_m[0] / res)
        gy0 = round(g.origin_xy_m[1] / res)
        iy, ix = np.nonzero(g.costs == int(Cost.LETHAL_OBSTACLE))
        cells.update(zip((ix + gx0).tolist(), (iy + gy0).tolist(), strict=True))
    rows: dict[int, list[int]] = {}
    for x, y in cells:
        rows.setdefault(y, []).append(x)
    out: list[NDArray[np.float64]] = []
    for y, xs in rows.items():
        xs.sort()
        runs: list[tuple[int, int]] = []
        for x in xs:
            if runs and x == runs[-1][1] + 1:
                runs[-1] = (runs[-1][0], x)
            else:
                runs.append((x, x))
        for first, last in runs:
            x0, x1, y0, y1 = first * res, (last + 1) * res, y * res, (y + 1) * res
            out.append(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64))
    return out


def map_polygons(recording: Recording) -> list[NDArray[np.float64]]:
    """What panel (a) draws: the scenario's obstacles at the end of the run, else the costmap."""
    if recording.scenario() is not None:
        end_s = float(recording.times_s[-1]) if recording.n_ticks else 0.0
        return recording.obstacles_at(end_s)
    return lethal_cells_polygons(recording.grids)


def run_label(recording: Recording) -> str:
    scenario = (recording.session.get("scenario") or {}).get("name") or recording.paths[0].stem
    c = recording.config.planner
    return f"{scenario} - {c.planner.value} ({c.variant.value})"


def _info(recording: Recording) -> dict[str, Any]:
    c = recording.config.planner
    return {
        "recording": str(recording.paths[0]),
        "scenario": (recording.session.get("scenario") or {}).get("name"),
        "source": recording.session.get("source"),
        "planner": c.planner.value,
        "variant": c.variant.value,
        "l_safe_m": c.safe_distance_m,
        "seed": recording.session.get("seed"),
        "duration_s": recording.duration_s,
        "complete": recording.truncated is None,
    }


def table_cell(v: Any, spec: str = ".4g") -> str:
    """A metric as a markdown table cell: None "-", booleans yes / no, floats by `spec`."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "inf" if math.isinf(v) else format(v, spec)
    return str(v)


def summary_markdown(recordings: Sequence[Recording], labels: Sequence[str], *, title: str) -> str:
    """A markdown page: one column per run, the run facts then the metrics."""
    rows_info = [_info(r) for r in recordings]
    rows_metrics = [recording_metrics(r) for r in recordings]
    head = "| | " + " | ".join(labels) + " |\n|---|" + "---|" * len(labels) + "\n"
    lines = [f"# {title}\n", "## Run\n", head.rstrip("\n")]
    for key in rows_info[0]:
        lines.append(f"| {key} | " + " | ".join(table_cell(r[key]) for r in rows_info) + " |")
    lines += ["", "## Metrics\n", head.rstrip("\n")]
    for key in rows_metrics[0]:
        lines.append(f"| {key} | " + " | ".join(table_cell(r[key]) for r in rows_metrics) + " |")
    for r in recordings:
        if r.truncated is not None:
            lines += ["", f"Note: {r.truncated}; the report covers the complete ticks."]
    return "\n".join(lines) + "\n"


def write_report(path: str | Path, out_dir: str | Path) -> list[Path]:
    """Figures and summary.md of one recording; returns the files written."""
    recording = Recording.open(path)
    if recording.n_ticks == 0:
        raise UserError(f"{path}: no complete tick in this recording")
    out = Path(out_dir)
    label = run_label(recording)
    written = write_figures(
        out, series_from_recording(recording), polygons=map_polygons(recording), title=label
    )
    summary = out / "summary.md"
    summary.write_text(summary_markdown([recording], [label], title=f"Run report: {label}"))
    return [*written, summary]


def side_by_side(images: Sequence[Path], labels: Sequence[str], path: Path) -> None:
    fig, axes = plt.subplots(1, len(images), figsize=(6.5 * len(images), 4.8))
    for ax, image, label in zip(np.atleast_1d(axes), images, labels, strict=True):
        ax.imshow(mpimg.imread(image))
        ax.set_title(label, fontsize=10)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def paths_overlay(
    series: Sequence[Series],
    labels: Sequence[str],
    polygons: Sequence[NDArray[np.float64]],
    path: Path,
) -> None:
    """The runs' paths on one map, a colour and line style per run (the per-run panels colour
    each path by pattern); a dot marks where each run first leaves pattern 0."""
    fig, ax = plt.subplots(figsize=(7, 5))
    for poly in polygons:
        closed = np.vstack([poly, poly[:1]])
        ax.fill(closed[:, 0], closed[:, 1], color="#343a40", alpha=0.85)
    styles = ("-", "--", "-.", ":")
    colours = ("#1c7ed6", "#e8590c", "#2f9e44", "#ae3ec9", "#f08c00", "#0b7285")
    for k, (s, label) in enumerate(zip(series, labels, strict=True)):
        colour = colours[k % len(colours)]
        ax.plot(s.x_m, s.y_m, styles[k % 4], color=colour, linewidth=1.6, label=label)
        avoiding = np.flatnonzero(s.pattern != 0)
        if avoiding.size:
            ax.plot(s.x_m[avoiding[0]], s.y_m[avoiding[0]], "o", color=colour, markersize=4)
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("paths")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _unique_labels(recordings: Sequence[Recording]) -> list[str]:
    labels = [run_label(r) for r in recordings]
    if len(set(labels)) < len(labels):
        labels = [f"{lab} [{r.paths[0].stem}]" for lab, r in zip(labels, recordings, strict=True)]
    return labels


def _slug(label: str) -> str:
    keep = [c if c.isalnum() or c in "-_" else "_" for c in label]
    return "".join(keep).strip("_").replace("__", "_")


def write_comparison(paths: Sequence[str | Path], out_dir: str | Path) -> list[Path]:
    """Side-by-side panels, one overlay of the paths and one summary for several runs."""
    recordings = [Recording.open(p) for p in paths]
    for p, r in zip(paths, recordings, strict=True):
        if r.n_ticks == 0:
            raise UserError(f"{p}: no complete tick in this recording")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    labels = _unique_labels(recordings)
    series = [series_from_recording(r) for r in recordings]
    written: list[Path] = []
    dirs: list[Path] = []
    for r, s, label in zip(recordings, series, labels, strict=True):
        d = out / _slug(label)
        dirs.append(d)
        written += write_figures(d, s, polygons=map_polygons(r), title=label)
    for panel in PANELS:
        target = out / f"compare_{panel}.png"
        side_by_side([d / f"{panel}.png" for d in dirs], labels, target)
        written.append(target)
    overlay = out / "compare_paths.png"
    paths_overlay(series, labels, map_polygons(recordings[0]), overlay)
    written.append(overlay)
    summary = out / "summary.md"
    summary.write_text(summary_markdown(recordings, labels, title="Comparison"))
    written.append(summary)
    return written
