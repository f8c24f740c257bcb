"""`semg study`: a 20-world study is deterministic whatever the jobs and the executor; outputs;
scenario files; refusals."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import pytest

from app.cli import main
from tests.shared_data import DATA_DIR

EMG_DIR = DATA_DIR / "emg" / "one-subject-myo"
needs_data = pytest.mark.skipif(not EMG_DIR.is_dir(), reason=f"no real recordings at {EMG_DIR}")
CONDITION_KEYS = [
    "runs",
    "success_rate",
    "success_ci95",
    "collision_rate",
    "time_s_median",
    "time_s_p90",
    "gestures_per_run",
    "wrong_gestures_per_run",
    "path_ratio_median",
]
STUDY = ["--worlds", "20", "--seed", "4", "--world-length", "3", "--conditions", "direct,ntbug2"]


def study(out: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> dict[str, Any]:
    code = main(["study", *STUDY, "--emg-data", str(EMG_DIR), "--out", str(out), "--json", *extra])
    assert code == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1  # one JSON object on stdout, nothing else
    return json.loads(lines[0])


def without_wall(d: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in d.items() if k != "wall_s"}


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(
        host="127.0.0.1",
        protocol="tcp://",
        n_workers=2,
        threads_per_worker=1,
        processes=False,
        dashboard_address=None,
    ) as c:
        assert c.scheduler_address.startswith("tcp://127.0.0.1:")
        yield c


@needs_data
def test_a_20_world_study_is_the_same_twice_with_1_and_2_jobs_and_on_dask(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], cluster: Any
) -> None:
    a = study(tmp_path / "a", capsys, "--jobs", "2")
    again = study(tmp_path / "again", capsys, "--jobs", "2")
    one = study(tmp_path / "one", capsys, "--jobs", "1")
    on_dask = study(tmp_path / "dask", capsys, "--executor", f"dask:{cluster.scheduler_address}")
    assert list(a) == ["seed", "worlds", "wall_s", "conditions", "paired"]
    assert (a["seed"], a["worlds"]) == (4, 20)
    assert list(a["conditions"]) == ["direct", "ntbug2"]
    for c in a["conditions"].values():
        assert list(c) == CONDITION_KEYS and c["runs"] == 20
    assert list(a["paired"]) == ["ntbug2 vs direct"]
    assert without_wall(again) == without_wall(a)
    assert without_wall(one) == without_wall(a)
    assert without_wall(on_dask) == without_wall(a)
    # the files agree too, run for run
    runs = {name: (tmp_path / name / "runs.csv").read_text() for name in ("a", "one", "dask")}
    assert runs["a"] == runs["one"] == runs["dask"]
    rows = list(csv.DictReader((tmp_path / "a" / "runs.csv").open()))
    assert len(rows) == 40 and {r["condition"] for r in rows} == {"direct", "ntbug2"}
    assert {r["kind"] for r in rows} == {"clutter", "corridor", "room", "trap"}
    for name in ("study.md", "study.json", "success_vs_density.png", "time_cdf.png"):
        assert (tmp_path / "a" / name).stat().st_size > 0
    assert (tmp_path / "a" / "examples.png").stat().st_size > 0
    assert json.loads((tmp_path / "a" / "study.json").read_text()) == a
    md = (tmp_path / "a" / "study.md").read_text()
    assert "| direct | 20 |" in md and "ntbug2 vs direct" in md


GOAL_SCENARIO = """
name = "box_goal"
duration_s = 120.0
[robot]
start_xy_m = [0.0, 0.0]
[[obstacles]]
polygon_m = [[1.5, -0.4], [1.9, -0.4], [1.9, 0.4], [1.5, 0.4]]
[[operator]]
t_s = 0.0
gesture = "wave_out"
effort = 1.0
[task]
goal_xy_m = [3.0, 0.0]
goal_radius_m = 0.3
time_limit_s = 90.0
"""


def test_scenario_files_run_with_the_simulated_operator(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "box_goal.toml"
    path.write_text(GOAL_SCENARIO)
    out = tmp_path / "out"
    args = ["--scenarios", str(path), "--worlds", "2", "--no-error-model", "--out", str(out)]
    code = main(["study", *args, "--json", "--conditions", "direct,ntbug1"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["worlds"] == 2
    rows = list(csv.DictReader((out / "runs.csv").open()))
    assert [(r["world"], r["condition"]) for r in rows] == [
        ("box_goal", "direct"),
        ("box_goal", "ntbug1"),
    ] * 2
    # the scripted "wave_out" (right) never happens: the operator heads for the goal
    assert all(r["outcome"] == "success" for r in rows)
    assert all(float(r["optimal_m"]) > 3.0 for r in rows)


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--worlds", "0"], "study: --worlds expects 1 or more, got 0"),
        (["--executor", "spark"], "study: --executor: expected local or dask:ADDRESS"),
        (["--conditions", "direct,bug3"], "unknown condition 'bug3'"),
        (["--jobs", "0"], "study: --jobs expects 1 or more, got 0"),
        (["--world-length", "1"], "study: --world-length: length_m: expected 3 .. 50 m"),
    ],
)
def test_bad_arguments_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], expected: str
) -> None:
    code = main(["study", "--out", str(tmp_path), "--no-error-model", *args])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and expected in err


def test_missing_out_task_and_recordings_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["study", "--worlds", "1"]) == 2
    assert "give the output folder with --out DIR" in capsys.readouterr().err
    no_task = tmp_path / "open.toml"
    no_task.write_text('name = "o"\nduration_s = 10.0\n[robot]\nstart_xy_m = [0.0, 0.0]\n')
    assert main(["study", "--scenarios", str(no_task), "--out", str(tmp_path / "o")]) == 2
    assert "task: the study needs a [task] table" in capsys.readouterr().err
    missing = tmp_path / "nowhere"
    assert main(["study", "--worlds", "1", "--emg-data", str(missing), "--out", str(tmp_path)]) == 2
    assert "no EMG recordings for the operator's error model" in capsys.readouterr().err
