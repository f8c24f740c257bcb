"""The committed study (`static/study/`, the README's table) is what the code produces: a few of
its worlds run again here give the same outcomes, gestures and times as its runs.csv, and its
summary counts agree with its rows.

Simulated numbers differ in their last digits between CPUs, and the operator's decisions can
shift by a tick, so times compare within 10 % and gesture counts within 3; the worlds picked
are successes with at least 30 s to spare under their time limit, far from any outcome edge.
"""

import csv
import json
from pathlib import Path

import pytest

from app.config import load_config
from app.study.conditions import parse_conditions
from app.study.runner import StudyTask, default_emg_dir, load_assets, run_world
from app.study.worlds import WorldParams

STUDY = Path(__file__).resolve().parents[2] / "static" / "study"
CONDITIONS = ("direct", "ntbug1", "ntbug2")


def _rows() -> list[dict[str, str]]:
    with (STUDY / "runs.csv").open() as f:
        return list(csv.DictReader(f))


def test_the_summary_counts_its_rows() -> None:
    rows = _rows()
    summary = json.loads((STUDY / "study.json").read_text())
    assert summary["worlds"] == 1000 and summary["seed"] == 0
    for name in CONDITIONS:
        mine = [r for r in rows if r["condition"] == name]
        got = summary["conditions"][name]
        assert got["runs"] == len(mine) == 1000
        successes = sum(r["outcome"] == "success" for r in mine)
        assert got["success_rate"] == pytest.approx(successes / 1000)
        assert got["success_ci95"][0] < got["success_rate"] <= got["success_ci95"][1]


@pytest.mark.slow
@pytest.mark.parametrize("index", [0, 1, 2, 3], ids=["clutter", "corridor", "room", "trap"])
def test_a_committed_world_runs_again_the_same(index: int) -> None:
    config = load_config(None)
    committed = {r["condition"]: r for r in _rows() if int(r["index"]) == index}
    assert all(
        r["outcome"] == "success" and float(r["time_s"]) + 30.0 < float(r["time_limit_s"])
        for r in committed.values()
    )
    world = run_world(
        StudyTask(0, index, WorldParams(safe_distance_m=config.planner.safe_distance_m)),
        config=config,
        conditions=parse_conditions(",".join(CONDITIONS)),
        assets=load_assets(default_emg_dir()),
    )
    for row in world.rows:
        old = committed[row["condition"]]
        assert row["world"] == old["world"]
        assert row["optimal_m"] == pytest.approx(float(old["optimal_m"]), rel=1e-6)
        assert row["outcome"] == old["outcome"]
        assert row["time_s"] == pytest.approx(float(old["time_s"]), rel=0.10)
        assert abs(row["gestures"] - int(old["gestures"])) <= 3
