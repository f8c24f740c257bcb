"""`semg gestures train|eval` end to end on the real recordings, and its refusals."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import app.cli
from app.cli import gestures as gestures_command
from app.emg_csv import load_stream_csv
from core.gestures import FeatureParams, LdaModel
from tests.shared_data import DATA_DIR

DATA = DATA_DIR / "emg" / "one-subject-myo"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"real EMG data folder absent: {DATA}")

Cli = Callable[..., tuple[int, str, str]]


@pytest.fixture
def cli(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> Cli:
    """Run `semg ARGS` through app.cli.main with only this subcommand registered."""
    monkeypatch.setattr(app.cli, "_SUBCOMMANDS", (gestures_command,))

    def run(*argv: str | Path) -> tuple[int, str, str]:
        rc = app.cli.main([str(a) for a in argv])
        out, err = capsys.readouterr()
        return rc, out, err

    return run


def _write(path: Path, rows: list[str]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(r + "\n" for r in rows))
    return path


def _good_rows(n: int, seed: int, scale: float) -> list[str]:
    rng = np.random.default_rng(seed)
    x = np.clip(np.rint(rng.normal(size=(n, 8)) * scale), -128, 127).astype(int)
    return [",".join(map(str, r)) for r in x]


def _tiny_root(tmp_path: Path) -> Path:
    root = tmp_path / "data"
    _write(root / "rest" / "a.csv", _good_rows(120, 0, 2.0))
    _write(root / "fist" / "a.csv", _good_rows(120, 1, 40.0))
    return root


# ---------------------------------------------------------------- the acceptance test


def _n_windows(path: Path, w: int = 50, inc: int = 10) -> int:
    rows = sum(1 for line in path.read_text().splitlines() if line.strip())
    return (rows - w) // inc + 1


@needs_data
def test_train_trials_1_3_eval_trials_4_6_at_least_97_percent(cli: Cli, tmp_path: Path) -> None:
    model_path = tmp_path / "model.json"
    rc, out, err = cli("gestures", "train", DATA, "--include", "trial[1-3]_*", "--out", model_path)
    assert (rc, err) == (0, "")
    assert "5 classes" in out and "30 files" in out
    assert [p.name for p in tmp_path.iterdir()] == ["model.json"]  # no temporary file left

    model = LdaModel.from_dict(json.loads(model_path.read_text()))
    assert model.class_names == ("fingers_spread", "fist", "rest", "wave_in", "wave_out")
    assert model.feature_params == FeatureParams()
    assert model.training["n_files"] == 30

    rc, out, err = cli("gestures", "eval", model_path, DATA, "--include", "trial[4-6]_*", "--json")
    assert (rc, err) == (0, "")
    result = json.loads(out)  # stdout is exactly one JSON object
    print(
        "accuracy", result["accuracy"], "balanced", result["balanced_accuracy"],
        "confusion", result["confusion"], "latency ms", result["latency_ms_median"],
    )  # fmt: skip
    test_files = sorted(DATA.glob("*/trial[4-6]_*.csv"))
    assert len(test_files) == 30
    assert result["n_windows"] == sum(_n_windows(p) for p in test_files)
    assert result["classes"] == list(model.class_names)
    confusion = np.array(result["confusion"])
    assert confusion.shape == (5, 5) and confusion.sum() == result["n_windows"]
    assert result["accuracy"] == pytest.approx(np.trace(confusion) / confusion.sum())
    recalls = np.diag(confusion) / confusion.sum(axis=1)
    assert result["balanced_accuracy"] == pytest.approx(recalls.mean())
    for i, name in enumerate(result["classes"]):
        assert result["per_class"][name]["recall"] == pytest.approx(recalls[i])
        precision = confusion[i, i] / confusion[:, i].sum()
        assert result["per_class"][name]["precision"] == pytest.approx(precision)
    assert result["accuracy"] >= 0.97
    assert result["balanced_accuracy"] >= 0.97
    assert 0.0 <= result["rejected_fraction"] <= 0.05
    assert result["latency_ms_median"] > 0.0


@needs_data
def test_eval_human_report(cli: Cli, tmp_path: Path) -> None:
    model_path = tmp_path / "m.json"
    assert cli("gestures", "train", DATA, "--include", "trial1_*", "--out", model_path)[0] == 0
    rc, out, _ = cli("gestures", "eval", model_path, DATA, "--include", "trial2_rep0*")
    assert rc == 0
    assert "accuracy" in out and "confusion (rows true, columns predicted)" in out
    assert "one live classification step: median" in out


@needs_data
def test_stream_csv_loads() -> None:
    stream = load_stream_csv(DATA / "stream.csv")
    assert stream.shape == (4900, 8) and stream.dtype == np.int16
    assert stream.min() >= -128 and stream.max() <= 127


# ---------------------------------------------------------------- refusals of bad input


def _assert_refused(result: tuple[int, str, str], *fragments: str) -> None:
    rc, out, err = result
    assert rc == 2
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("semg: "), err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


@pytest.mark.parametrize(
    ("line", "fragment"),
    [
        ("1,2,x,4,5,6,7,8", ":3: column 3 is not an integer: 'x'"),
        ("1,2,3,4,5,6,7", ":3: expected 8 integer columns, got 7"),
        ("1,2,3,4,5,6,7,8,9", ":3: expected 8 integer columns, got 9"),
        ("1,2,3,4,5,6,7,300", ":3: column 8 value 300 outside -128..127"),
        ("1.5,2,3,4,5,6,7,8", ":3: column 1 is not an integer: '1.5'"),
        ("", ":3: expected 8 integer columns, got 1"),
    ],
)
def test_bad_cell_refused_with_file_and_line(
    cli: Cli, tmp_path: Path, line: str, fragment: str
) -> None:
    root = _tiny_root(tmp_path)
    rows = _good_rows(100, 2, 5.0)
    bad = _write(root / "fist" / "bad.csv", [*rows[:2], line, *rows[2:]])
    _assert_refused(
        cli("gestures", "train", root, "--out", tmp_path / "m.json"), str(bad), fragment
    )
    assert not (tmp_path / "m.json").exists()


def test_short_file_refused(cli: Cli, tmp_path: Path) -> None:
    root = _tiny_root(tmp_path)
    short = _write(root / "rest" / "short.csv", _good_rows(49, 3, 2.0))
    _assert_refused(
        cli("gestures", "train", root, "--out", tmp_path / "m.json"),
        str(short),
        "49 rows, fewer than one window (50 samples)",
    )


def test_empty_class_folder_refused(cli: Cli, tmp_path: Path) -> None:
    root = _tiny_root(tmp_path)
    (root / "wave_in").mkdir()
    _assert_refused(
        cli("gestures", "train", root, "--out", tmp_path / "m.json"),
        str(root / "wave_in"),
        "no CSV files",
    )
    # an --include that matches nothing in a class folder is refused the same way
    _assert_refused(
        cli(
            "gestures",
            "train",
            _tiny_root(tmp_path / "b"),
            "--include",
            "z*",
            "--out",
            tmp_path / "m.json",
        ),
        "no CSV files matching 'z*'",
    )


def test_bad_roots_refused(cli: Cli, tmp_path: Path) -> None:
    _assert_refused(
        cli("gestures", "train", tmp_path / "nope", "--out", tmp_path / "m.json"),
        str(tmp_path / "nope"),
        "not a folder",
    )
    (tmp_path / "flat").mkdir()
    _assert_refused(
        cli("gestures", "train", tmp_path / "flat", "--out", tmp_path / "m.json"),
        "no class folders",
    )
    root = tmp_path / "one"
    _write(root / "rest" / "a.csv", _good_rows(100, 0, 2.0))
    _assert_refused(
        cli("gestures", "train", root, "--out", tmp_path / "m.json"), "need >= 2 class folders"
    )
    _assert_refused(
        cli("gestures", "train", _tiny_root(tmp_path), "--out", tmp_path / "no" / "m.json"),
        "does not exist",
    )


def test_bad_flags_refused(cli: Cli, tmp_path: Path) -> None:
    root = _tiny_root(tmp_path)
    _assert_refused(
        cli("gestures", "train", root, "--out", tmp_path / "m.json", "--window-samples", "2"),
        "window_samples: expected at least 3 samples, got 2",
    )
    _assert_refused(cli("gestures", "train", root), "--out")
    _assert_refused(cli("gestures"), "{train,eval}")


# ---------------------------------------------------------------- model refusals


def _trained(cli: Cli, tmp_path: Path) -> tuple[Path, Path]:
    root = _tiny_root(tmp_path)
    model_path = tmp_path / "m.json"
    rc, _, err = cli("gestures", "train", root, "--out", model_path)
    assert (rc, err) == (0, "")
    return root, model_path


def test_tiny_train_eval_round_trip(cli: Cli, tmp_path: Path) -> None:
    root, model_path = _trained(cli, tmp_path)
    rc, out, _ = cli("gestures", "eval", model_path, root, "--json")
    assert rc == 0
    result = json.loads(out)
    # 120 rows per file: (120 - 50) // 10 + 1 = 8 windows, 2 files
    assert result["n_windows"] == 16 and result["accuracy"] == 1.0
    assert result["classes"] == ["fist", "rest"]


def test_model_channel_mismatch_refused(cli: Cli, tmp_path: Path) -> None:
    fp = FeatureParams(n_channels=4)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(40, fp.n_features)) + np.repeat([[0.0], [3.0]], 20, axis=0)
    model = LdaModel.fit(x, np.repeat([0, 1], 20), class_names=["fist", "rest"], feature_params=fp)
    model_path = tmp_path / "four.json"
    model_path.write_text(json.dumps(model.to_dict()))
    root = _tiny_root(tmp_path)
    _assert_refused(
        cli("gestures", "eval", model_path, root),
        str(model_path),
        "model expects 4 EMG channels, the stream has 8",
    )


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        (lambda d: d | {"format_version": 2}, "unsupported model format_version 2"),
        (lambda d: d | {"feature_params": d["feature_params"] | {"lag": 1}}, "'lag'"),
        (lambda d: d | {"weights": d["weights"][:-1]}, "weights must have shape (32, 2)"),
    ],
)
def test_bad_model_file_refused(
    cli: Cli, tmp_path: Path, edit: Callable[[dict], dict], fragment: str
) -> None:
    root, model_path = _trained(cli, tmp_path)
    model_path.write_text(json.dumps(edit(json.loads(model_path.read_text()))))
    _assert_refused(cli("gestures", "eval", model_path, root), str(model_path), fragment)


def test_not_json_and_missing_model_refused(cli: Cli, tmp_path: Path) -> None:
    root, model_path = _trained(cli, tmp_path)
    model_path.write_text('{\n "format_version": 1,\n oops\n}')
    _assert_refused(cli("gestures", "eval", model_path, root), f"{model_path}:3: not a JSON model")
    _assert_refused(
        cli("gestures", "eval", tmp_path / "gone.json", root), "gone.json: no such model file"
    )


def test_eval_class_unknown_to_model_refused(cli: Cli, tmp_path: Path) -> None:
    root, model_path = _trained(cli, tmp_path)
    shutil.copytree(root / "fist", root / "pinch")
    _assert_refused(
        cli("gestures", "eval", model_path, root), "['pinch'] are not classes of the model"
    )
