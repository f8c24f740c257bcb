"""Wall time of the suite (`semg run --suite`), and a profile of one headless run."""

from __future__ import annotations

import contextlib
import cProfile
import csv
import io
import pstats
import tempfile
import time
from pathlib import Path
from typing import Any

from app.config import Config
from app.errors import UserError
from app.run import scenario_config, simulate
from app.scenario import builtin_scenarios, load_scenario
from app.suite import default_jobs, run_suite, selected_combinations


def bench_suite(scenarios: list[str] | None) -> dict[str, Any]:
    """Wall time of `semg run --suite` (all four planner x variant combinations, figures)."""
    names = scenarios if scenarios is not None else builtin_scenarios()
    with tempfile.TemporaryDirectory(prefix="semg-bench-suite-") as tmp:
        out_dir = Path(tmp) / "suite"
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            run_suite(
                [load_scenario(n) for n in names],
                selected_combinations(),
                base=Config(),
                seed=0,
                out_dir=out_dir,
                record=False,
                jobs=default_jobs(),
            )
        wall = time.perf_counter() - t0
        # The runs' own simulation wall times (suite.csv): the rest is figures and processes.
        with (out_dir / "suite.csv").open(newline="") as fh:
            sim_s = sum(float(row["wall_time_s"]) for row in csv.DictReader(fh))
    return {
        "suite_wall_s": wall,
        "suite_scenarios": list(names),
        "suite_runs": 4 * len(names),
        "suite_simulation_s": sim_s,
    }


def write_profile(path: Path, scenario: str = "l_shape", *, top: int = 25) -> str:
    """cProfile of one headless scenario run to path (pstats); returns the top of it as text."""
    config = Config()
    sc = load_scenario(scenario)
    cfg = scenario_config(config, sc, planner=None, variant=None)
    simulate(sc, config=cfg, seed=0, keep_records=False)  # warm caches and imports
    prof = cProfile.Profile()
    prof.enable()
    simulate(sc, config=cfg, seed=0, keep_records=False)
    prof.disable()
    try:
        prof.dump_stats(str(path))
    except OSError as err:
        raise UserError(f"{path}: cannot write the profile: {err.strerror}") from None
    text = io.StringIO()
    pstats.Stats(prof, stream=text).sort_stats("tottime").print_stats(top)
    return text.getvalue()
