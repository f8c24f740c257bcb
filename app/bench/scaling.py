"""Scaling: tick time vs beams, costmap window, costmap resolution and MPC horizon, with the
growth of the stage that scales next to what the algorithm implies."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from app.bench.stages import BEAMS, TickBench
from app.bench.stats import linear_fit, slope
from app.config import Config

WINDOWS_M = (3.0, 6.0, 12.0)
RESOLUTIONS_M = (0.05, 0.025, 0.01)
HORIZONS = (3, 10, 30)


def _with_costmap(config: Config, **changes: Any) -> Config:
    return replace(config, costmap=replace(config.costmap, **changes))


def bench_scaling(config: Config, *, n_ticks: int, rounds: int = 5) -> dict[str, Any]:
    """Tick time vs beams, costmap window and resolution, MPC horizon (rows per parameter).

    Every configuration is built first, then all are ticked in `rounds` turns of
    n_ticks / rounds ticks each (see `TickBench`). Window and resolution use the `room`
    scenario (walls on every side, so a larger or finer window holds more lethal cells).
    """
    benches: list[tuple[str, float, TickBench]] = []
    for beams in BEAMS:
        benches.append(("beams", beams, TickBench(config, n_beams=beams)))
    for w in WINDOWS_M:
        cfg = _with_costmap(config, width_m=w, height_m=w)
        benches.append(("window_m", w, TickBench(cfg, scenario="room")))
    for res in RESOLUTIONS_M:
        benches.append(
            (
                "resolution_m",
                res,
                TickBench(_with_costmap(config, resolution_m=res), scenario="room"),
            )
        )
    for h in HORIZONS:
        cfg = replace(config, mpc=replace(config.mpc, horizon=h))
        benches.append(("horizon", h, TickBench(cfg)))
    per_round = max(1, n_ticks // rounds)
    for _ in range(rounds):
        for _, _, bench in benches:
            bench.run(per_round)
    rows: dict[str, list[dict[str, Any]]] = {
        k: [] for k in ("beams", "window_m", "resolution_m", "horizon")
    }
    for key, value, bench in benches:
        b = bench.summary()
        row: dict[str, Any] = {key: value, "tick_us_median": b["stages"]["total"]["median"]}
        if key == "horizon":
            row["mpc_us_median"] = b["stages"]["mpc"]["median"]
        else:
            row["costmap_us_median"] = b["stages"]["costmap_update"]["median"]
        if key in ("window_m", "resolution_m"):
            row["lethal_cells"] = b["lethal_cells"]
        rows[key].append(row)
    rows_beams, rows_window = rows["beams"], rows["window_m"]
    rows_res, rows_horizon = rows["resolution_m"], rows["horizon"]

    def vs_lethal(rows: list[dict[str, Any]]) -> dict[str, float]:
        pairs = [(r["lethal_cells"], r["costmap_us_median"]) for r in rows if r["lethal_cells"]]
        return linear_fit([p[0] for p in pairs], [p[1] for p in pairs])

    def fit_and_exponent(rows: list[dict[str, Any]], x: str, y: str) -> dict[str, Any]:
        xs, ys = [r[x] for r in rows], [r[y] for r in rows]
        return {"fit": linear_fit(xs, ys), "exponent": slope(xs, ys)}

    sparse = "O(lethal cells + beams), not O(window cells): the map is sparse"
    growth = {
        "beams": {
            "stage": "costmap_update",
            **fit_and_exponent(rows_beams, "beams", "costmap_us_median"),
            "implied": "linear in beams",
        },
        "window_m": {
            "stage": "costmap_update",
            "fit_vs_lethal_cells": vs_lethal(rows_window),
            "implied": sparse,
        },
        "resolution_m": {
            "stage": "costmap_update",
            "fit_vs_lethal_cells": vs_lethal(rows_res),
            "implied": sparse,
        },
        "horizon": {
            "stage": "mpc",
            **fit_and_exponent(rows_horizon, "horizon", "mpc_us_median"),
            "implied": "linear in Phi for the build (4 Phi scalars, one gather); OSQP's work "
            "grows with its 6 Psi + 3 Phi constraint rows",
        },
    }
    return {
        "beams": rows_beams,
        "window_m": rows_window,
        "resolution_m": rows_res,
        "horizon": rows_horizon,
        "growth": growth,
    }
