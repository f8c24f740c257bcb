"""The classifier: linear discriminant analysis over standardised Hudgins features.

A shared (pooled within-class) covariance of the standardised features, Ledoit-Wolf shrinkage
towards a scaled identity (so a rank-deficient covariance, e.g. a dead channel, still inverts),
uniform class priors, class probabilities by the softmax of the discriminants. Portable,
versioned JSON through to_dict / from_dict.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg

from core.gestures.features import FeatureParams
from core.params import check_value, declare

_SHRINKAGE = declare(doc="Ledoit-Wolf shrinkage intensity, forced", ge=0.0, le=1.0)

FORMAT_VERSION = 1
MODEL_KIND = "lda"


def _ledoit_wolf_shrinkage(centered: NDArray[np.float64]) -> float:
    """Ledoit-Wolf (2004) optimal intensity for shrinking the covariance of centred (n, d) data
    towards mu I, mu = trace / d."""
    n, d = centered.shape
    x2 = centered**2
    emp_cov_trace = x2.sum(axis=0) / n
    mu = emp_cov_trace.sum() / d
    beta_ = float(np.sum(x2.T @ x2))
    delta_ = float(np.sum((centered.T @ centered) ** 2)) / n**2
    beta = (beta_ / n - delta_) / (d * n)
    delta = (delta_ - 2.0 * mu * emp_cov_trace.sum() + d * mu**2) / d
    beta = min(beta, delta)
    return 0.0 if beta <= 0.0 else float(beta / delta)


def _softmax(scores: NDArray[np.float64]) -> NDArray[np.float64]:
    z = scores - scores.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)


@dataclass(frozen=True, slots=True, eq=False)
class LdaModel:
    """Linear discriminant over standardised features z = (x - mean) / scale.

    Discriminant of class k: g_k(x) = z . weights[:, k] + bias[k]; probabilities softmax(g).
    mean, scale: (d,); weights: (d, K); bias: (K,); d = feature_params.n_features.
    """

    class_names: tuple[str, ...]
    feature_params: FeatureParams
    mean: NDArray[np.float64]
    scale: NDArray[np.float64]
    weights: NDArray[np.float64]
    bias: NDArray[np.float64]
    shrinkage: float = 0.0
    training: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        k = len(self.class_names)
        d = self.feature_params.n_features
        if k < 2:
            raise ValueError(f"class_names must hold >= 2 classes, got {list(self.class_names)}")
        if len(set(self.class_names)) != k:
            raise ValueError(f"class_names must be unique, got {list(self.class_names)}")
        for name, arr, shape in (
            ("mean", self.mean, (d,)),
            ("scale", self.scale, (d,)),
            ("weights", self.weights, (d, k)),
            ("bias", self.bias, (k,)),
        ):
            if arr.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite")
        if not np.all(self.scale > 0):
            raise ValueError("scale must be > 0 everywhere")

    @property
    def n_channels(self) -> int:
        return self.feature_params.n_channels

    @staticmethod
    def fit(
        x: ArrayLike,
        labels: ArrayLike,
        *,
        class_names: Sequence[str],
        feature_params: FeatureParams,
        shrinkage: float | None = None,
        training: Mapping[str, Any] | None = None,
    ) -> LdaModel:
        """Fit on x: (m, d) features with labels: (m,) int indices into class_names.

        shrinkage None picks the Ledoit-Wolf intensity; a number in [0, 1] forces it.
        Priors are uniform (a live stream should not lean towards the most-recorded class).
        """
        xs = np.asarray(x, dtype=np.float64)
        y = np.asarray(labels)
        k = len(class_names)
        if xs.ndim != 2 or xs.shape[1] != feature_params.n_features:
            raise ValueError(
                f"x must be (m, {feature_params.n_features}) features, got shape {xs.shape}"
            )
        if y.shape != (xs.shape[0],):
            raise ValueError(f"labels must be ({xs.shape[0]},), got shape {y.shape}")
        counts = np.bincount(y, minlength=k) if y.size else np.zeros(k, dtype=int)
        if counts.shape[0] != k or np.any(counts < 2):
            raise ValueError(
                f"every class needs >= 2 windows; counts per class "
                f"{dict(zip(class_names, counts.tolist(), strict=False))}"
            )
        if shrinkage is not None:
            check_value("shrinkage", shrinkage, _SHRINKAGE)
        mean = xs.mean(axis=0)
        scale = xs.std(axis=0)
        scale = np.where(scale > 1e-12, scale, 1.0)
        z = (xs - mean) / scale
        means = np.stack([z[y == c].mean(axis=0) for c in range(k)])  # (K, d)
        centered = z - means[y]
        m, d = z.shape
        gamma = _ledoit_wolf_shrinkage(centered) if shrinkage is None else float(shrinkage)
        cov = centered.T @ centered / max(m - k, 1)
        target = np.trace(cov) / d
        cov_s = (1.0 - gamma) * cov + gamma * target * np.eye(d)
        cov_s += 1e-10 * max(target, 1e-12) * np.eye(d)  # keeps a rank-deficient case solvable
        weights = linalg.solve(cov_s, means.T, assume_a="pos")  # (d, K)
        bias = -0.5 * np.einsum("kd,dk->k", means, weights) + math.log(1.0 / k)
        return LdaModel(
            class_names=tuple(class_names),
            feature_params=feature_params,
            mean=mean,
            scale=scale,
            weights=np.asarray(weights, dtype=np.float64),
            bias=np.asarray(bias, dtype=np.float64),
            shrinkage=gamma,
            training=dict(training or {}),
        )

    def discriminants(self, x: ArrayLike) -> NDArray[np.float64]:
        """(m, d) or (d,) features -> (m, K) or (K,) linear discriminants."""
        z = (np.asarray(x, dtype=np.float64) - self.mean) / self.scale
        return z @ self.weights + self.bias

    def predict_proba(self, x: ArrayLike) -> NDArray[np.float64]:
        """(m, d) or (d,) features -> (m, K) or (K,) class probabilities (rows sum to 1)."""
        return _softmax(self.discriminants(x))

    def predict(self, x: ArrayLike) -> NDArray[np.int64]:
        """(m, d) features -> (m,) index of the most probable class."""
        return np.asarray(np.argmax(self.discriminants(x), axis=-1), dtype=np.int64)

    def check_compatible(self, feature_params: FeatureParams, n_channels: int) -> None:
        """Refuse (ValueError) a stream whose feature settings or channel count differ."""
        if n_channels != self.n_channels:
            raise ValueError(
                f"model expects {self.n_channels} EMG channels, the stream has {n_channels}"
            )
        mine, theirs = self.feature_params.to_dict(), feature_params.to_dict()
        diffs = [
            f"{key}: model {mine[key]}, stream {theirs[key]}"
            for key in mine
            if mine[key] != theirs[key]
        ]
        if diffs:
            raise ValueError(
                "model feature settings do not match the stream (" + "; ".join(diffs) + ")"
            )

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict (lists of floats), with "format_version"."""
        return {
            "format_version": FORMAT_VERSION,
            "kind": MODEL_KIND,
            "class_names": list(self.class_names),
            "feature_params": self.feature_params.to_dict(),
            "feature_names": self.feature_params.feature_names(),
            "n_channels": self.n_channels,
            "mean": self.mean.tolist(),
            "scale": self.scale.tolist(),
            "weights": self.weights.tolist(),
            "bias": self.bias.tolist(),
            "shrinkage": self.shrinkage,
            "training": dict(self.training),
        }

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> LdaModel:
        """Inverse of to_dict; ValueError naming what is wrong for anything unexpected."""
        if not isinstance(data, Mapping):
            raise ValueError(f"a model must be a JSON object, got {type(data).__name__}")
        version = data.get("format_version")
        if version != FORMAT_VERSION:
            raise ValueError(
                f"unsupported model format_version {version!r} (this program reads "
                f"{FORMAT_VERSION})"
            )
        if data.get("kind") != MODEL_KIND:
            raise ValueError(f"unsupported model kind {data.get('kind')!r} (expected 'lda')")
        required = {
            "class_names",
            "feature_params",
            "n_channels",
            "mean",
            "scale",
            "weights",
            "bias",
        }
        optional = {"format_version", "kind", "feature_names", "shrinkage", "training"}
        missing = sorted(required - set(data))
        if missing:
            raise ValueError(f"model is missing {missing}")
        unknown = sorted(set(data) - required - optional)
        if unknown:
            raise ValueError(f"model has unknown key(s) {unknown}")
        fp = data["feature_params"]
        if not isinstance(fp, Mapping):
            raise ValueError("model feature_params must be an object")
        params = FeatureParams.from_dict(fp)
        if data["n_channels"] != params.n_channels:
            raise ValueError(
                f"model n_channels {data['n_channels']!r} disagrees with its feature_params "
                f"({params.n_channels})"
            )
        names = data.get("feature_names")
        if names is not None and list(names) != params.feature_names():
            raise ValueError("model feature_names do not match its feature settings")
        classes = data["class_names"]
        if not isinstance(classes, list) or not all(isinstance(c, str) for c in classes):
            raise ValueError("model class_names must be a list of strings")
        try:
            arrays = {
                key: np.asarray(data[key], dtype=np.float64)
                for key in ("mean", "scale", "weights", "bias")
            }
        except (TypeError, ValueError) as err:
            raise ValueError(f"model arrays must be numbers: {err}") from err
        training = data.get("training", {})
        return LdaModel(
            class_names=tuple(classes),
            feature_params=params,
            shrinkage=float(data.get("shrinkage", 0.0)),
            training=dict(training) if isinstance(training, Mapping) else {},
            **arrays,
        )
