"""Gesture models as files, fitted on and scored against class folders of recordings.

Used by `semg gestures train|eval` and the console's training panel. A class folder holds
`<class>/<anything>.csv` recordings (app.emg_csv); windows never span two files.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.emg_csv import Recording
from app.errors import UserError
from core.gestures import FeatureParams, GestureDecoder, LdaModel, features, windows

LATENCY_STEPS = 400


def feature_matrix(
    recordings: Sequence[Recording], class_names: Sequence[str], params: FeatureParams
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Windows of every file (never across files) -> features (m, d) and labels (m,)."""
    index = {name: i for i, name in enumerate(class_names)}
    xs, ys = [], []
    for rec in recordings:
        f = features(windows(rec.samples, params), params)
        xs.append(f)
        ys.append(np.full(f.shape[0], index[rec.class_name], dtype=np.int64))
    return np.concatenate(xs), np.concatenate(ys)


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON to a temporary file beside `path`, then rename it over `path`."""
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise UserError(f"{path}: folder {folder} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(data, fh, indent=1)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_model(path: Path) -> LdaModel:
    """Read a model file; UserError naming the file for anything wrong with it."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(f"{path}: no such model file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise UserError(f"{path}: cannot read model: {err}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise UserError(f"{path}:{err.lineno}: not a JSON model file: {err.msg}") from None
    try:
        return LdaModel.from_dict(data)
    except (ValueError, TypeError) as err:
        raise UserError(f"{path}: {err}") from None


def fit_model(
    recordings: Sequence[Recording],
    class_names: Sequence[str],
    *,
    params: FeatureParams,
    shrinkage: float | None,
    training: Mapping[str, Any],
) -> tuple[LdaModel, float]:
    """An LDA on every window of the recordings, and its accuracy on those windows. `training`
    is stored in the model (where it was trained); the window counts are added to it."""
    x, y = feature_matrix(recordings, class_names, params)
    model = LdaModel.fit(
        x,
        y,
        class_names=class_names,
        feature_params=params,
        shrinkage=shrinkage,
        training={
            **training,
            "n_windows": int(x.shape[0]),
            "windows_per_class": {name: int(np.sum(y == i)) for i, name in enumerate(class_names)},
        },
    )
    return model, float(np.mean(model.predict(x) == y))


def _latency_ms(model: LdaModel, samples: NDArray[np.int16]) -> tuple[float, float]:
    """Median and 95th percentile time of one live step (push one increment -> one decision)."""
    fp = model.feature_params
    decoder = GestureDecoder(model)
    inc = fp.increment_samples
    n_needed = fp.window_samples + inc * (LATENCY_STEPS + 1)
    reps = -(-n_needed // samples.shape[0])
    stream = np.tile(samples, (reps, 1))[:n_needed]
    decoder.push(stream[: fp.window_samples])
    times = []
    for i in range(LATENCY_STEPS):
        lo = fp.window_samples + i * inc
        t0 = time.perf_counter()
        decoder.push(stream[lo : lo + inc])
        times.append(time.perf_counter() - t0)
    t = np.asarray(times) * 1e3
    return float(np.median(t)), float(np.percentile(t, 95))


def evaluate(
    model: LdaModel, recordings: Sequence[Recording], *, reject_below: float
) -> dict[str, Any]:
    """Window-level scores of `model` on labelled recordings (all classes must be the model's).

    confusion[i][j]: windows of true class i predicted as class j (model class order).
    rejected_fraction: windows whose best probability is below reject_below.
    """
    classes = list(model.class_names)
    unknown = sorted({r.class_name for r in recordings} - set(classes))
    if unknown:
        raise UserError(
            f"class folder(s) {unknown} are not classes of the model (classes: {classes})"
        )
    x, y = feature_matrix(recordings, classes, model.feature_params)
    proba = model.predict_proba(x)
    pred = np.argmax(proba, axis=1)
    k = len(classes)
    confusion = np.zeros((k, k), dtype=np.int64)
    np.add.at(confusion, (y, pred), 1)
    support = confusion.sum(axis=1)
    predicted = confusion.sum(axis=0)
    tp = np.diag(confusion)
    per_class: dict[str, dict[str, Any]] = {}
    recalls = []
    for i, name in enumerate(classes):
        recall = float(tp[i] / support[i]) if support[i] else None
        precision = float(tp[i] / predicted[i]) if predicted[i] else None
        if recall is not None:
            recalls.append(recall)
        per_class[name] = {"precision": precision, "recall": recall, "n_windows": int(support[i])}
    median_ms, p95_ms = _latency_ms(model, recordings[0].samples)
    return {
        "accuracy": float(np.mean(pred == y)),
        "balanced_accuracy": float(np.mean(recalls)),
        "classes": classes,
        "confusion": confusion.tolist(),
        "per_class": per_class,
        "rejected_fraction": float(np.mean(proba.max(axis=1) < reject_below)),
        "reject_below": reject_below,
        "n_windows": int(y.shape[0]),
        "n_files": len(recordings),
        "latency_ms_median": median_ms,
        "latency_ms_p95": p95_ms,
    }
