"""Scores of the classifier: confusion matrices and leave-one-group-out cross-validation."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from core.gestures.features import FeatureParams
from core.gestures.model import LdaModel


def confusion_matrix(true: ArrayLike, predicted: ArrayLike, *, n_classes: int) -> NDArray[np.int64]:
    """(K, K) counts: [i, j] = windows of true class i predicted as class j."""
    t = np.asarray(true, dtype=np.int64)
    p = np.asarray(predicted, dtype=np.int64)
    if t.shape != p.shape or t.ndim != 1:
        raise ValueError(f"true and predicted must be equal (m,) arrays, got {t.shape}, {p.shape}")
    out = np.zeros((n_classes, n_classes), dtype=np.int64)
    np.add.at(out, (t, p), 1)
    return out


@dataclass(frozen=True, slots=True, eq=False)
class CrossValidation:
    """Leave-one-group-out scores. confusion: (K, K) summed over the folds (every window is
    predicted exactly once, by the model that did not see its group); fold_accuracy: per held-out
    group, in `groups` order."""

    class_names: tuple[str, ...]
    groups: tuple[int, ...]
    confusion: NDArray[np.int64]
    fold_accuracy: tuple[float, ...]

    @property
    def n_windows(self) -> int:
        return int(self.confusion.sum())

    @property
    def accuracy(self) -> float:
        n = self.n_windows
        return float(np.trace(self.confusion) / n) if n else math.nan

    @property
    def recall(self) -> tuple[float, ...]:
        support = self.confusion.sum(axis=1)
        diag = np.diag(self.confusion)
        return tuple(float(d / s) if s else math.nan for d, s in zip(diag, support, strict=True))

    @property
    def balanced_accuracy(self) -> float:
        r = [v for v in self.recall if not math.isnan(v)]
        return float(np.mean(r)) if r else math.nan


def cross_validate_groups(
    x: ArrayLike,
    labels: ArrayLike,
    *,
    groups: ArrayLike,
    class_names: Sequence[str],
    feature_params: FeatureParams,
    shrinkage: float | None = None,
) -> CrossValidation:
    """Leave-one-group-out (e.g. leave-one-repetition-out) accuracy of `LdaModel.fit`.

    x: (m, d) features, labels: (m,) class indices, groups: (m,) int group of each window (the
    repetition it was recorded in). Needs >= 2 groups; each fold trains on the other groups.
    """
    xs = np.asarray(x, dtype=np.float64)
    y = np.asarray(labels, dtype=np.int64)
    g = np.asarray(groups, dtype=np.int64)
    if g.shape != y.shape:
        raise ValueError(f"groups must be {y.shape}, got {g.shape}")
    uniq = tuple(int(v) for v in np.unique(g))
    if len(uniq) < 2:
        raise ValueError(f"cross-validation needs >= 2 groups (repetitions), got {list(uniq)}")
    k = len(class_names)
    confusion = np.zeros((k, k), dtype=np.int64)
    fold_acc: list[float] = []
    for held in uniq:
        test = g == held
        model = LdaModel.fit(
            xs[~test],
            y[~test],
            class_names=class_names,
            feature_params=feature_params,
            shrinkage=shrinkage,
        )
        pred = model.predict(xs[test])
        confusion += confusion_matrix(y[test], pred, n_classes=k)
        fold_acc.append(float(np.mean(pred == y[test])))
    return CrossValidation(tuple(class_names), uniq, confusion, tuple(fold_acc))
