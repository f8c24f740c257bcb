"""`semg run --suite`: every planner x variant per scenario, one table, figures, recordings."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from app.cli import build_parser
from app.errors import UserError
from app.recording.reader import Recording
from app.replay import replay_recording
from app.scenario import SCENARIO_DIR, builtin_scenarios
from app.suite import COMBINATIONS, Progress, selected_combinations
from core.ntbug import Planner, Variant
from tests.app import sim_runs


@pytest.fixture(scope="module")
def suite_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The suite over one 4 s copy of l_shape, robust variant only, with the runs recorded."""
    root = tmp_path_factory.mktemp("suite")
    text = (SCENARIO_DIR / "l_shape.toml").read_text()
    lines = [
        "duration_s = 4.0" if line.startswith("duration_s") else line for line in text.splitlines()
    ]
    scenario = root / "tiny.toml"
    scenario.write_text("\n".join(lines).replace('name = "l_shape"', 'name = "tiny"') + "\n")
    suite = ["run", "--suite", str(scenario), "--variant", "robust"]
    args = build_parser().parse_args(
        [*suite, "--out", str(root / "out"), "--record-runs", "--jobs", "2"]
    )
    assert args.func(args) == 0
    serial = build_parser().parse_args([*suite, "--out", str(root / "serial"), "--jobs", "1"])
    assert serial.func(serial) == 0
    return root / "out"


def test_parallel_runs_give_the_serial_numbers(suite_out: Path) -> None:
    def rows(path: Path) -> list[dict[str, str]]:
        with path.open() as fh:
            out = list(csv.DictReader(fh))
        timing = ("wall_time_s", "realtime_factor", "tick_us_median", "tick_us_p99")
        return [{k: v for k, v in r.items() if k not in timing} for r in out]

    assert rows(suite_out / "suite.csv") == rows(suite_out.parent / "serial" / "suite.csv")


def test_suite_table_has_a_row_per_planner_and_variant(suite_out: Path) -> None:
    with (suite_out / "suite.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["planner"], r["variant"]) for r in rows] == [
        ("ntbug1", "robust"),
        ("ntbug2", "robust"),
    ]
    assert all(r["scenario"] == "tiny" and r["n_ticks"] == "81" for r in rows)
    table = [
        line
        for line in (suite_out / "suite.md").read_text().splitlines()
        if line.startswith("| tiny")
    ]
    assert len(table) == 2
    for row, line in zip(rows, table, strict=True):
        cells = [c.strip() for c in line.split("|")[1:-1]]
        assert cells[1:3] == [row["planner"], row["variant"]]
        assert cells[5] == f"{float(row['path_length_m']):.3g}"


def test_suite_writes_figures_and_comparisons(suite_out: Path) -> None:
    for p, v in selected_combinations(variant="robust"):
        d = suite_out / "tiny" / f"{p.value}-{v.value}"
        assert (d / "overview.png").is_file() and (d / "a_map.png").is_file()
    for name in ("compare_paths.png", "compare_a_map.png"):
        rgb = mpimg.imread(suite_out / "tiny" / name)[..., :3]
        assert np.any(rgb < 0.95, axis=-1).mean() > 0.02
    md = (suite_out / "suite.md").read_text()
    assert "(tiny/compare_paths.png)" in md and "(tiny/ntbug2-robust/overview.png)" in md


def test_suite_recordings_replay_exactly(suite_out: Path) -> None:
    recording = Recording.open(suite_out / "tiny" / "ntbug1-robust.mcap")
    assert recording.config.planner.planner.value == "ntbug1"
    assert replay_recording(recording).differing_ticks == []


def test_default_is_both_planners_and_both_variants() -> None:
    assert selected_combinations() == list(COMBINATIONS)
    assert {(p.value, v.value) for p, v in COMBINATIONS} == {
        ("ntbug1", "literal"),
        ("ntbug1", "robust"),
        ("ntbug2", "literal"),
        ("ntbug2", "robust"),
    }
    assert selected_combinations(planner="ntbug2") == [
        (Planner.NTBUG2, Variant.LITERAL),
        (Planner.NTBUG2, Variant.ROBUST),
    ]


def test_suite_needs_out() -> None:
    args = build_parser().parse_args(["run", "--suite"])
    with pytest.raises(UserError, match="--out"):
        args.func(args)


def test_progress_bar_lines_when_not_a_terminal() -> None:
    stream = io.StringIO()
    progress = Progress(2, stream=stream, width=4)
    progress.step("a")
    progress.finish_step("a")
    progress.step("b")
    progress.finish_step("b")
    lines = stream.getvalue().splitlines()
    assert [line.split()[0] for line in lines] == ["[##--]", "[####]"]
    assert [line.split()[1] for line in lines] == ["1/2", "2/2"]


COMMITTED = Path(__file__).resolve().parents[2] / "static" / "suite"
README = Path(__file__).resolve().parents[2] / "README.md"


def _committed_rows() -> list[dict[str, str]]:
    with (COMMITTED / "suite.csv").open() as fh:
        return list(csv.DictReader(fh))


def test_committed_suite_covers_every_builtin_scenario_and_combination() -> None:
    rows = _committed_rows()
    got = sorted((r["scenario"], r["planner"], r["variant"]) for r in rows)
    want = sorted((name, p.value, v.value) for name in builtin_scenarios() for p, v in COMBINATIONS)
    assert got == want
    for r in rows:
        figures = COMMITTED / r["scenario"] / f"{r['planner']}-{r['variant']}"
        assert (figures / "overview.png").is_file()


@pytest.mark.parametrize("row", _committed_rows(), ids=lambda r: "-".join(list(r.values())[:3]))
def test_committed_suite_agrees_with_a_fresh_run(row: dict[str, str]) -> None:
    """The qualitative columns of static/suite/suite.csv against a fresh run on the same seed.
    The literal variant's chattering outcome depends on the host's last floating-point bits
    (README: "What the literal variant does"), so only "collided" is compared for it."""
    fresh = sim_runs.run(row["scenario"], row["planner"], row["variant"]).summary
    assert str(fresh["collided"]) == row["collided"]
    if row["variant"] == Variant.ROBUST.value:
        assert str(fresh["returned_to_line"]) == row["returned_to_line"]
        assert str(fresh["final_pattern"]) == row["final_pattern"]


def test_readme_experiment_rows_are_the_committed_suite_rows() -> None:
    """Every row of the README's table of the paper's experiments is a row of suite.md."""
    suite = set((COMMITTED / "suite.md").read_text().splitlines())
    section = README.read_text().split("## The paper's experiments, reproduced")[1]
    section = section.split("\n## ")[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and "---" not in line]
    rows = [line for line in rows if not line.startswith("| scenario ")]
    assert len(rows) == 12  # l_shape, concave, static_dynamic x 4
    assert [line for line in rows if line not in suite] == []
