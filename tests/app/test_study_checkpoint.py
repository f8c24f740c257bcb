"""`semg study` keeps every finished world: interrupted by Ctrl-C or SIGTERM (in a real child
process, with a process pool), it exits 130 with one line, and `--resume` runs only the rest to
the same runs.csv and JSON as a study that ran through; torn lines, other settings and a
forgotten --resume are handled without losing what was kept."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from app.cli import main
from app.study import checkpoint
from app.study.runner import WorldRuns
from tests.refusals import one_line_refusal
from tests.waits import wait_until

STUDY = [
    "study",
    "--worlds",
    "4",
    "--seed",
    "7",
    "--world-length",
    "3",
    "--conditions",
    "direct,ntbug1",
    "--no-error-model",
    "--json",
]


def finished_worlds(path: Path) -> int:
    if not path.exists():
        return 0
    lines = [json.loads(x) for x in path.read_text().splitlines() if x.endswith("}")]
    return sum(1 for obj in lines if "rows" in obj)


def interrupt_after(out: Path, worlds: int, sig: signal.Signals, *extra: str) -> str:
    """Run the study in a child with 2 workers; once `worlds` more worlds are in the checkpoint,
    send sig; the child must exit 130 with one line on stderr after its progress lines.
    Returns that line."""
    ckpt = out / checkpoint.FILE_NAME
    before = finished_worlds(ckpt)
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", *STUDY, "--out", str(out), "--jobs", "2", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_until(
            lambda: finished_worlds(ckpt) >= before + worlds or proc.poll() is not None,
            timeout_s=300,
            what=f"{worlds} more finished worlds in {ckpt}",
        )
        assert proc.poll() is None, "the study ended before it could be interrupted"
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert stdout == ""
    last = stderr.strip().splitlines()[-1]
    assert "Traceback" not in stderr
    assert last.startswith("semg: study: interrupted after "), stderr
    return last


def in_process(out: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> dict[str, Any]:
    code = main([*STUDY, "--out", str(out), "--jobs", "1", *extra])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return json.loads(captured.out)


def without_wall(d: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in d.items() if k != "wall_s"}


def test_an_interrupted_study_resumes_to_the_outputs_of_one_that_ran_through(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    through = in_process(tmp_path / "through", capsys)
    assert not (tmp_path / "through" / checkpoint.FILE_NAME).exists()

    out = tmp_path / "cut"
    ckpt = out / checkpoint.FILE_NAME
    line = interrupt_after(out, 1, signal.SIGINT)
    kept = finished_worlds(ckpt)
    assert 1 <= kept < 4
    assert f"after {kept} of 4 worlds; they are kept in {ckpt}" in line
    assert "--resume" in line

    # Forgetting --resume: refused in one line, the checkpoint untouched.
    saved = ckpt.read_bytes()
    assert main([*STUDY, "--out", str(out), "--jobs", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err == (
        f"semg: {ckpt}: an interrupted study is kept here; add --resume to run the rest, "
        f"or delete the file to start over"
    )
    assert ckpt.read_bytes() == saved
    # Resuming with another seed or other conditions: refused, naming the setting.
    for extra, named in (
        (["--seed", "8"], "(seed: 7 there, 8 now)"),
        (["--conditions", "direct"], '(conditions: ["direct", "ntbug1"] there, ["direct"] now)'),
    ):
        assert main([*STUDY, "--out", str(out), "--jobs", "1", "--resume", *extra]) == 2
        assert named in capsys.readouterr().err.strip().splitlines()[-1]
    assert ckpt.read_bytes() == saved

    # A second session stopped by SIGTERM after one more world, then a third to the end.
    if kept < 3:
        interrupt_after(out, 1, signal.SIGTERM, "--resume")
        assert finished_worlds(ckpt) > kept
    resumed = in_process(out, capsys, "--resume")
    assert without_wall(resumed) == without_wall(through)
    assert (out / "runs.csv").read_bytes() == (tmp_path / "through" / "runs.csv").read_bytes()
    assert not ckpt.exists()  # nothing left to resume
    header = (out / "study.md").read_text().splitlines()[4]
    assert "sessions (resumed)" in header


def world(index: int) -> WorldRuns:
    rng = np.random.default_rng(index)
    return WorldRuns(
        world={"world": f"w{index}", "kind": "clutter", "density": float(rng.random())},
        rows=(
            {"index": index, "condition": "direct", "time_s": float(rng.random()), "x": None},
            {"index": index, "condition": "ntbug1", "success": True, "gestures": 3},
        ),
        paths={"direct": rng.random((7, 2)), "ntbug1": np.zeros((0, 2))},
        polygons=(rng.random((4, 2)), rng.random((5, 2))),
        optimal_path=rng.random((3, 2)) if index % 2 else None,
        goal=(1.0 / 3.0, 2.0, 0.3),
    )


def same_optional(a: NDArray[np.float64] | None, b: NDArray[np.float64] | None) -> bool:
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))


def same(a: WorldRuns, b: WorldRuns) -> bool:
    return (
        a.world == b.world
        and a.rows == b.rows
        and a.goal == b.goal
        and a.paths.keys() == b.paths.keys()
        and all(np.array_equal(a.paths[k], b.paths[k]) for k in a.paths)
        and len(a.polygons) == len(b.polygons)
        and all(np.array_equal(p, q) for p, q in zip(a.polygons, b.polygons, strict=True))
        and same_optional(a.optimal_path, b.optimal_path)
    )


def test_worlds_come_back_bit_for_bit_and_a_torn_last_line_runs_again(tmp_path: Path) -> None:
    path = tmp_path / checkpoint.FILE_NAME
    settings = {"seed": 1, "worlds": 3}
    w = checkpoint.Writer(path, settings, append=False)
    w.add(0, world(0))
    w.add(1, world(1))
    w.end_session(12.5)
    w.close()
    whole = path.read_text()
    torn = json.dumps(checkpoint.world_to_json(2, world(2)))
    path.write_text(whole + torn[: len(torn) // 2])  # killed while writing world 2

    got = checkpoint.load(path, settings)
    assert sorted(got.worlds) == [0, 1] and got.wall_s == 12.5 and got.sessions == 1
    assert all(same(got.worlds[k], world(k)) for k in (0, 1))

    w = checkpoint.Writer(path, settings, append=True)  # the torn end is cut off first
    w.add(2, world(2))
    w.close()
    again = checkpoint.load(path, settings)
    assert sorted(again.worlds) == [0, 1, 2] and same(again.worlds[2], world(2))


def test_other_settings_and_broken_files_are_refused_in_one_line(tmp_path: Path) -> None:
    path = tmp_path / checkpoint.FILE_NAME
    w = checkpoint.Writer(path, {"seed": 1, "worlds": 3}, append=False)
    w.add(0, world(0))
    w.close()
    text = one_line_refusal(checkpoint.load, path, {"seed": 2, "worlds": 3})
    assert text == (
        f"{path}: the interrupted study there has other settings (seed: 1 there, 2 now); "
        "resume it with its own settings, or delete the file to start over"
    )
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0], "{not json", lines[1]]) + "\n")
    text = one_line_refusal(checkpoint.load, path, {"seed": 1, "worlds": 3})
    assert text.startswith(f"{path}:2: not a JSON object")
    path.write_text('{"seed": 1}\n')
    text = one_line_refusal(checkpoint.load, path, {})
    assert text.startswith(f"{path}:1: not a study checkpoint")
