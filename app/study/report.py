"""The study's outputs: runs.csv, study.md (the tables and what they say) and the figures.

Figures (matplotlib, Agg): `success_vs_density.png` (success rate per density bin of the clutter
worlds with Wilson intervals, and per world kind), `time_cdf.png` (the fraction of runs that
reached the goal by each time: each curve ends at its success rate), `examples.png` (a grid of
worlds, each with the optimal path and every condition's path).
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from app.report import table_cell
from app.study.runner import WorldRuns
from app.study.stats import wilson_interval

RUN_COLUMNS = (
    "index",
    "world",
    "kind",
    "density",
    "optimal_m",
    "time_limit_s",
    "condition",
    "outcome",
    "success",
    "collision",
    "time_s",
    "min_clearance_m",
    "gestures",
    "stop_gestures",
    "wrong_gestures",
    "missed_gestures",
    "safety_stop_s",
    "avoiding_s",
    "boxed_in_s",
    "path_m",
    "path_ratio",
    "final_goal_distance_m",
    "reaction_s_mean",
    "detail",
)
COLOURS = ("#1c7ed6", "#e8590c", "#2f9e44", "#ae3ec9", "#f08c00", "#0b7285")


def write_runs_csv(rows: Sequence[Mapping[str, Any]], path: Path) -> None:
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(RUN_COLUMNS)
        for r in rows:
            writer.writerow(["" if r.get(k) is None else r.get(k) for k in RUN_COLUMNS])


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _num(x: float | None, fmt: str = ".1f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def headline_table(summary: Mapping[str, Any], extra: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The per-condition table (markdown lines)."""
    lines = [
        "| condition | runs | success (95 % CI) | collisions | timeouts | time median / p90 (s) "
        "| gestures / run | wrong / run | missed / run | safety stop (s / run) | path / optimal "
        "(median) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, c in summary["conditions"].items():
        e = extra[name]
        lo, hi = c["success_ci95"]
        lines.append(
            f"| {name} | {c['runs']} | {_pct(c['success_rate'])} ({100 * lo:.1f}-{100 * hi:.1f}) "
            f"| {_pct(c['collision_rate'])} | {e['timeouts']} | {_num(c['time_s_median'])} / "
            f"{_num(c['time_s_p90'])} | {_num(c['gestures_per_run'], '.2f')} | "
            f"{_num(c['wrong_gestures_per_run'], '.2f')} | {_num(e['missed_per_run'], '.2f')} | "
            f"{_num(e['safety_stop_s_mean'], '.2f')} | {_num(c['path_ratio_median'], '.3f')} |"
        )
    return lines


def paired_table(paired: Mapping[str, Mapping[str, Any]]) -> list[str]:
    lines = [
        "| comparison (second - first) | worlds | both / only first / only second / neither "
        "| success diff (95 % CI) | McNemar p | time diff median (s) | gestures diff (mean) "
        "| path ratio diff (median) | safety stop diff (s, mean) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, p in paired.items():
        lo, hi = p["success_rate_diff_ci95"]
        lines.append(
            f"| {name} | {p['worlds']} | {p['both_succeed']} / {p['only_first_succeeds']} / "
            f"{p['only_second_succeeds']} / {p['neither_succeeds']} | "
            f"{100 * p['success_rate_diff']:+.1f} pp ({100 * lo:+.1f} .. {100 * hi:+.1f}) | "
            f"{table_cell(p['mcnemar_p'], '.3g')} | {_num(p['time_s_median_diff'], '+.1f')} | "
            f"{_num(p['gestures_mean_diff'], '+.2f')} | {_num(p['path_ratio_median_diff'], '+.3f')}"
            f" | {_num(p['safety_stop_s_mean_diff'], '+.2f')} |"
        )
    return lines


def by_kind_table(rows: Sequence[Mapping[str, Any]], conditions: Sequence[str]) -> list[str]:
    kinds = list(dict.fromkeys(r["kind"] for r in rows))
    lines = [
        "| world kind | worlds | " + " | ".join(f"{c} success" for c in conditions) + " |",
        "|---|---|" + "---|" * len(conditions),
    ]
    for kind in kinds:
        cells = []
        n = 0
        for c in conditions:
            sel = [r for r in rows if r["kind"] == kind and r["condition"] == c]
            n = len(sel)
            wins = sum(1 for r in sel if r["success"])
            lo, hi = wilson_interval(wins, n)
            cells.append(f"{_pct(wins / n if n else None)} ({100 * lo:.0f}-{100 * hi:.0f})")
        lines.append(f"| {kind} | {n} | " + " | ".join(cells) + " |")
    return lines


def findings(summary: Mapping[str, Any], rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Plain sentences read off the numbers: each paired comparison, and the world kinds where
    a shared-control condition succeeds less often than direct control."""
    out = []
    for name, p in summary["paired"].items():
        lo, hi = p["success_rate_diff_ci95"]
        verdict = "excludes" if lo > 0 or hi < 0 else "includes"
        out.append(
            f"- {name}: success {100 * p['success_rate_diff']:+.1f} percentage points "
            f"(95 % CI {100 * lo:+.1f} .. {100 * hi:+.1f}, which {verdict} zero; McNemar p "
            f"{table_cell(p['mcnemar_p'], '.3g')}) on {p['worlds']} worlds; where both succeed "
            f"the median time differs by {_num(p['time_s_median_diff'], '+.1f')} s and the path "
            f"ratio by {_num(p['path_ratio_median_diff'], '+.3f')}; gestures per run "
            f"{_num(p['gestures_mean_diff'], '+.2f')}."
        )
    conditions = list(summary["conditions"])
    if "direct" in conditions:
        for c in conditions:
            if c == "direct":
                continue
            worse = []
            for kind in dict.fromkeys(r["kind"] for r in rows):
                a = [r for r in rows if r["kind"] == kind and r["condition"] == "direct"]
                b = [r for r in rows if r["kind"] == kind and r["condition"] == c]
                sa = sum(r["success"] for r in a) / len(a) if a else 0.0
                sb = sum(r["success"] for r in b) / len(b) if b else 0.0
                if sb < sa:
                    worse.append(f"{kind} ({100 * sb:.1f} % vs {100 * sa:.1f} %)")
            if worse:
                out.append(f"- {c} succeeds less often than direct control in: {', '.join(worse)}.")
            else:
                out.append(f"- {c} succeeds at least as often as direct control in every kind.")
    return out


def write_markdown(
    path: Path,
    *,
    summary: Mapping[str, Any],
    extra: Mapping[str, Mapping[str, Any]],
    rows: Sequence[Mapping[str, Any]],
    header: Sequence[str],
) -> None:
    conditions = list(summary["conditions"])
    lines = ["# Operator study in simulation", "", *header, ""]
    lines += ["## Per condition", "", *headline_table(summary, extra), ""]
    lines += [
        "Success: the robot's centre inside the goal circle within the time limit without a "
        "collision. Times and path ratios are over successful runs (path / optimal: the path "
        "driven over the shortest path to the goal circle that keeps l_safe from every "
        "obstacle); gestures are the operator's "
        "performances (workload), wrong the classifier's commands that were not the one "
        "intended, missed the performances that ended without the command shown; safety stop "
        "is the time the safety stage cut a commanded motion.",
        "",
        "## Paired on the same worlds and operator seeds",
        "",
        *paired_table(summary["paired"]),
        "",
        "## By world kind",
        "",
        *by_kind_table(rows, conditions),
        "",
        "## What it says",
        "",
        *findings(summary, rows),
        "",
        "## Figures",
        "",
        "![success against clutter density](success_vs_density.png)",
        "",
        "![completion times](time_cdf.png)",
        "",
        "![example worlds](examples.png)",
        "",
    ]
    path.write_text("\n".join(lines))


def plot_success_vs_density(
    rows: Sequence[Mapping[str, Any]], conditions: Sequence[str], path: Path, *, bins: int = 5
) -> None:
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2))
    clutter = [r for r in rows if r["kind"] == "clutter"]
    if clutter:
        dens = np.array(sorted({(r["index"], r["density"]) for r in clutter}))[:, 1]
        edges = np.quantile(dens, np.linspace(0, 1, min(bins, len(dens)) + 1))
        edges[-1] += 1e-12
        for k, c in enumerate(conditions):
            xs, ys, lo, hi = [], [], [], []
            for a, b in itertools.pairwise(edges):
                sel = [r for r in clutter if r["condition"] == c and a <= r["density"] < b]
                if not sel:
                    continue
                wins = sum(1 for r in sel if r["success"])
                low, high = wilson_interval(wins, len(sel))
                xs.append(float(np.mean([r["density"] for r in sel])))
                ys.append(wins / len(sel))
                lo.append(max(0.0, ys[-1] - low))
                hi.append(max(0.0, high - ys[-1]))
            ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=3, color=COLOURS[k % 6], label=c)
        ax.set_xlabel("clutter density (covered fraction of the field)")
        ax.set_ylabel("success rate")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title("clutter worlds: success against density (95 % Wilson)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    kinds = list(dict.fromkeys(r["kind"] for r in rows))
    width = 0.8 / max(1, len(conditions))
    for k, c in enumerate(conditions):
        rates: list[float] = []
        errs: list[list[float]] = [[], []]
        for kind in kinds:
            sel = [r for r in rows if r["kind"] == kind and r["condition"] == c]
            wins = sum(1 for r in sel if r["success"])
            rate = wins / len(sel) if sel else 0.0
            low, high = wilson_interval(wins, len(sel))
            rates.append(rate)
            errs[0].append(max(0.0, rate - low))
            errs[1].append(max(0.0, high - rate))
        x = np.arange(len(kinds)) + (k - (len(conditions) - 1) / 2) * width
        bx.bar(x, rates, width, yerr=errs, capsize=2, color=COLOURS[k % 6], label=c)
    bx.set_xticks(np.arange(len(kinds)), kinds)
    bx.set_ylim(0, 1.05)
    bx.set_ylabel("success rate")
    bx.set_title("by world kind")
    bx.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_time_cdf(rows: Sequence[Mapping[str, Any]], conditions: Sequence[str], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for k, c in enumerate(conditions):
        sel = [r for r in rows if r["condition"] == c]
        times = np.sort([r["time_s"] for r in sel if r["success"]])
        if not sel:
            continue
        frac = np.arange(1, times.size + 1) / len(sel)
        ax.step(
            np.concatenate([[0.0], times]),
            np.concatenate([[0.0], frac]),
            where="post",
            color=COLOURS[k % 6],
            label=f"{c} ({100 * times.size / len(sel):.1f} %)",
        )
    ax.set_xlabel("completion time (s)")
    ax.set_ylabel("fraction of runs at the goal")
    ax.set_ylim(0, 1.02)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("completion times (failures never arrive)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def pick_examples(worlds: Sequence[WorldRuns], *, count: int = 8) -> list[WorldRuns]:
    """Up to `count` worlds, the same number of each kind: first those where the conditions'
    outcomes differ, then the first ones."""
    kinds = list(dict.fromkeys(w.world["kind"] for w in worlds))
    per = max(1, count // max(1, len(kinds)))
    chosen: list[WorldRuns] = []
    for kind in kinds:
        of_kind = [w for w in worlds if w.world["kind"] == kind]
        differ = [w for w in of_kind if len({r["outcome"] for r in w.rows}) > 1]
        same = [w for w in of_kind if w not in differ]
        chosen += (differ + same)[:per]
    return chosen[:count]


def plot_examples(worlds: Sequence[WorldRuns], conditions: Sequence[str], path: Path) -> None:
    n = len(worlds)
    if n == 0:
        return
    cols = min(4, n)
    rows_n = math.ceil(n / cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(4.2 * cols, 3.6 * rows_n), squeeze=False)
    for ax in axes.flat[n:]:
        ax.axis("off")
    styles = ("-", "--", "-.", ":")
    for ax, w in zip(axes.flat, worlds, strict=False):
        for poly in w.polygons:
            closed = np.vstack([poly, poly[:1]])
            ax.fill(closed[:, 0], closed[:, 1], color="#343a40", alpha=0.85)
        if w.optimal_path is not None:
            ax.plot(w.optimal_path[:, 0], w.optimal_path[:, 1], color="0.6", lw=2.5, alpha=0.6)
        gx, gy, gr = w.goal
        ax.add_patch(plt.Circle((gx, gy), gr, color="#fa5252", alpha=0.35))
        for k, c in enumerate(conditions):
            p = w.paths.get(c)
            if p is None:
                continue
            row = next(r for r in w.rows if r["condition"] == c)
            mark = {"success": "", "collision": " x", "timeout": " (t/o)"}[row["outcome"]]
            ax.plot(
                p[:, 0], p[:, 1], styles[k % 4], color=COLOURS[k % 6], lw=1.3, label=f"{c}{mark}"
            )
        ax.set_aspect("equal")
        ax.set_title(f"{w.world['world']}  ({w.world['detail']})", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.legend(fontsize=6, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
