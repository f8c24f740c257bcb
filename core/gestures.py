"""Gesture recognition from raw sEMG: Hudgins features, a linear discriminant, live decisions.

Pipeline (issue 5):
- `windows`: overlapping windows over the raw stream, `window_samples` long (250 ms at 200 Hz),
  one every `increment_samples` (50 ms).
- Hudgins time-domain features per channel: mean absolute value, zero crossings, slope sign
  changes (both with a noise threshold) and waveform length. Feature vector layout, for C
  channels: [MAV_1..MAV_C, ZC_1..ZC_C, SSC_1..SSC_C, WL_1..WL_C].
- `LdaModel`: linear discriminant analysis with a shared (pooled within-class) covariance of the
  standardised features, Ledoit-Wolf shrinkage towards a scaled identity (so a rank-deficient
  covariance, e.g. a dead channel, still inverts), uniform class priors, class probabilities by
  the softmax of the discriminants. Portable, versioned JSON through to_dict / from_dict.
- `GestureDecoder`: streaming windows -> probabilities -> `PostProcessor`: rejection below a
  probability, majority vote over the last windows, a hold time before a new direction command.
  Classes mapped to "stop" bypass vote and hold.

Classes are names chosen at training time; commands are plain strings (see COMMANDS) so this
module does not depend on the console's command enum.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg

from core.params import ParamError, check_params, check_value, declare, param

FORMAT_VERSION = 1
MODEL_KIND = "lda"
FEATURE_KINDS = ("mav", "zc", "ssc", "wl")

COMMANDS = ("forward", "backward", "left", "right", "stop", "none")
DEFAULT_COMMAND_MAP: Mapping[str, str] = MappingProxyType(
    {
        "fist": "forward",
        "fingers_spread": "backward",
        "wave_in": "left",
        "wave_out": "right",
        "double_tap": "stop",
        "rest": "none",
    }
)


_SHRINKAGE = declare(doc="Ledoit-Wolf shrinkage intensity, forced", ge=0.0, le=1.0)


@dataclass(frozen=True, slots=True)
class FeatureParams:
    """Windowing and feature settings. Thresholds are in raw sample units (Myo int8 counts).

    zc_threshold: a zero crossing counts only if |x_k - x_k+1| >= zc_threshold.
    ssc_threshold: a slope sign change counts only if (x_k - x_k-1)(x_k - x_k+1) >= it.
    """

    window_samples: int = param(50, ge=3, unit="samples", doc="length of a window")
    increment_samples: int = param(10, ge=1, unit="samples", doc="a new window every this many")
    zc_threshold: float = param(3.0, ge=0.0, le=1e9, doc="noise threshold of a zero crossing")
    ssc_threshold: float = param(3.0, ge=0.0, le=1e9, doc="noise threshold of a slope change")
    n_channels: int = param(8, ge=1, doc="EMG channels")
    sample_rate_hz: float = param(200.0, gt=0.0, le=1e6, unit="Hz", doc="EMG sample rate")
    # The stream the model is for (core.emg_stream checks a live stream against them):
    units: str = param("counts", doc="a core.emg_stream.EmgUnits value; the thresholds are in it")
    channel_labels: tuple[str, ...] = param((), doc="() unlabelled, else one label per channel")

    def __post_init__(self) -> None:
        check_params(self)
        if self.channel_labels and len(self.channel_labels) != self.n_channels:
            raise ParamError(
                "channel_labels",
                f"expected {self.n_channels} labels or none, got {len(self.channel_labels)}",
            )

    @property
    def n_features(self) -> int:
        return len(FEATURE_KINDS) * self.n_channels

    def feature_names(self) -> list[str]:
        return [f"{k}_ch{c + 1}" for k in FEATURE_KINDS for c in range(self.n_channels)]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> FeatureParams:
        known = set(FeatureParams.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown feature setting(s) {unknown}; known: {sorted(known)}")
        missing = sorted(known - set(data) - _FEATURE_KEYS_SINCE_V1)
        if missing:
            raise ValueError(f"missing feature setting(s) {missing}")
        values = dict(data)
        if "channel_labels" in values:
            values["channel_labels"] = tuple(str(v) for v in values["channel_labels"])
        return FeatureParams(**values)


_FEATURE_KEYS_SINCE_V1 = frozenset({"units", "channel_labels"})
"""Feature settings older model files lack; they take the defaults (Myo: counts, unlabelled)."""


@dataclass(frozen=True, slots=True)
class PostParams:
    """Live post-processing. A class needs a strict majority of the last vote_windows windows;
    a direction class must stay the voted class for hold_s before its command is issued."""

    reject_below: float = param(0.6, ge=0.0, le=1.0, doc="below this probability: abstain")
    vote_windows: int = param(5, ge=1, le=100, unit="windows", doc="length of the majority vote")
    hold_s: float = param(0.3, ge=0.0, le=3600.0, unit="s", doc="a direction holds this long")

    def __post_init__(self) -> None:
        check_params(self)


@dataclass(frozen=True, slots=True)
class GestureParams(PostParams):
    """The config's [gestures] section: live post-processing (the fields of PostParams) and the
    class -> command map. commands: "class=command" entries over DEFAULT_COMMAND_MAP, e.g.
    ("thumbs_up=left", "wave_in=none"); command one of COMMANDS."""

    commands: tuple[str, ...] = param((), doc='"class=command" entries over the default map')

    def __post_init__(self) -> None:
        check_params(self)
        self.command_map()

    def post(self) -> PostParams:
        return PostParams(self.reject_below, self.vote_windows, self.hold_s)

    def command_map(self) -> dict[str, str]:
        out = dict(DEFAULT_COMMAND_MAP)
        for entry in self.commands:
            name, sep, command = (part.strip() for part in str(entry).partition("="))
            if not sep or not name:
                raise ValueError(f"commands: expected 'class=command' entries, got {entry!r}")
            out[name] = command
        return check_command_map(out)


# ---------------------------------------------------------------- windows and features


def windows(samples: ArrayLike, params: FeatureParams) -> NDArray[np.int64] | NDArray[np.float64]:
    """Windows over a record: samples (n, C) -> (m, window_samples, C) int64 (float64 for
    float samples).

    Window j covers samples [j * inc, j * inc + w); m = (n - w) // inc + 1 (0 if n < w).
    """
    arr = np.asarray(samples)
    if arr.ndim != 2 or arr.shape[1] != params.n_channels:
        raise ValueError(f"samples must be (n, {params.n_channels}), got shape {arr.shape}")
    arr = arr.astype(np.float64 if arr.dtype.kind == "f" else np.int64, copy=False)
    w, inc = params.window_samples, params.increment_samples
    if arr.shape[0] < w:
        return np.zeros((0, w, params.n_channels), dtype=arr.dtype)
    view = np.lib.stride_tricks.sliding_window_view(arr, w, axis=0)  # (n - w + 1, C, w)
    return np.ascontiguousarray(view[::inc].transpose(0, 2, 1))


def mean_absolute_value(win: ArrayLike) -> NDArray[np.float64]:
    """MAV = (1/N) sum_k |x_k| over axis -2: (..., N, C) -> (..., C)."""
    x = np.asarray(win, dtype=np.float64)
    return np.abs(x).mean(axis=-2)


def zero_crossings(win: ArrayLike, threshold: float) -> NDArray[np.float64]:
    """ZC: count of k with x_k x_k+1 < 0 and |x_k - x_k+1| >= threshold. (..., N, C) -> (..., C)."""
    x = np.asarray(win, dtype=np.float64)
    a, b = x[..., :-1, :], x[..., 1:, :]
    return ((a * b < 0) & (np.abs(a - b) >= threshold)).sum(axis=-2).astype(np.float64)


def slope_sign_changes(win: ArrayLike, threshold: float) -> NDArray[np.float64]:
    """SSC: count of interior k with f = (x_k - x_k-1)(x_k - x_k+1) > 0 and f >= threshold.

    (..., N, C) -> (..., C). Flat runs (f = 0) never count, whatever the threshold.
    """
    x = np.asarray(win, dtype=np.float64)
    f = (x[..., 1:-1, :] - x[..., :-2, :]) * (x[..., 1:-1, :] - x[..., 2:, :])
    return ((f > 0) & (f >= threshold)).sum(axis=-2).astype(np.float64)


def waveform_length(win: ArrayLike) -> NDArray[np.float64]:
    """WL = sum_k |x_k+1 - x_k| over axis -2: (..., N, C) -> (..., C)."""
    x = np.asarray(win, dtype=np.float64)
    return np.abs(np.diff(x, axis=-2)).sum(axis=-2)


def features(win: ArrayLike, params: FeatureParams) -> NDArray[np.float64]:
    """Hudgins features: (..., N, C) windows -> (..., 4 C) [MAV, ZC, SSC, WL] blocks."""
    x = np.asarray(win, dtype=np.float64)
    return np.concatenate(
        [
            mean_absolute_value(x),
            zero_crossings(x, params.zc_threshold),
            slope_sign_changes(x, params.ssc_threshold),
            waveform_length(x),
        ],
        axis=-1,
    )


# ---------------------------------------------------------------- the classifier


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


# ---------------------------------------------------------------- live decisions


def check_command_map(command_map: Mapping[str, str]) -> dict[str, str]:
    """A validated copy of a class -> command map (values from COMMANDS)."""
    out: dict[str, str] = {}
    for name, command in command_map.items():
        if command not in COMMANDS:
            raise ValueError(
                f"command for class {name!r} must be one of {list(COMMANDS)}, got {command!r}"
            )
        out[str(name)] = command
    return out


@dataclass(frozen=True, slots=True)
class Decision:
    """The outcome of one window.

    end_sample: samples consumed when the window closed (its exclusive end); stamp_s: that
    instant in seconds since the decoder started (end_sample / sample_rate_hz).
    class_name / probability: the window's most probable class and its probability;
    rejected: probability below reject_below (the window abstains from the vote).
    voted_class: the class holding a strict majority of the last vote_windows windows, or None.
    command: the command of the class behind this decision ("none" if none);
    new_command: True exactly when `command` is issued now.
    """

    end_sample: int
    stamp_s: float
    class_name: str
    probability: float
    rejected: bool
    voted_class: str | None
    command: str
    new_command: bool


class PostProcessor:
    """Window probabilities -> decisions: rejection, majority vote, hold, stop wins.

    - A window whose best probability is below reject_below abstains.
    - The voted class needs more than vote_windows / 2 of the last vote_windows windows.
      A window without a majority keeps the previous voted class (ambiguity is not a change).
    - A class mapped to a direction issues its command once it has been the voted class for
      hold_s; it is issued once per episode (the voted class must change before it can be
      issued again).
    - A class mapped to "stop" issues "stop" on the first accepted window where it is the most
      probable class, bypassing vote and hold, and clears the vote history: a direction
      afterwards needs a fresh majority and hold.
    """

    def __init__(
        self,
        class_names: Sequence[str],
        *,
        post: PostParams | None = None,
        command_map: Mapping[str, str] = DEFAULT_COMMAND_MAP,
        sample_rate_hz: float = 200.0,
    ) -> None:
        self.class_names = tuple(class_names)
        self.post = post if post is not None else PostParams()
        cmap = check_command_map(command_map)
        self._commands = tuple(cmap.get(name, "none") for name in self.class_names)
        self._rate_hz = float(sample_rate_hz)
        self._hold_samples = round(self.post.hold_s * self._rate_hz)
        self._votes: deque[int | None] = deque(maxlen=self.post.vote_windows)
        self._voted: int | None = None
        self._voted_since = 0
        self._voted_issued = False
        self._in_stop = False

    def command_of(self, class_name: str) -> str:
        return self._commands[self.class_names.index(class_name)]

    def reset(self) -> None:
        self._votes.clear()
        self._voted = None
        self._voted_issued = False
        self._in_stop = False

    def step(self, probabilities: ArrayLike, end_sample: int) -> Decision:
        """One window: probabilities (K,) in class_names order, ending at end_sample."""
        p = np.asarray(probabilities, dtype=np.float64)
        best = int(np.argmax(p))
        prob = float(p[best])
        rejected = prob < self.post.reject_below
        stamp_s = end_sample / self._rate_hz
        name = self.class_names[best]

        if not rejected and self._commands[best] == "stop":
            first = not self._in_stop
            self._in_stop = True
            self._votes.clear()
            self._voted, self._voted_since, self._voted_issued = best, end_sample, True
            return Decision(end_sample, stamp_s, name, prob, False, name, "stop", first)
        self._in_stop = False

        self._votes.append(None if rejected else best)
        counts: dict[int, int] = {}
        for v in self._votes:
            if v is not None:
                counts[v] = counts.get(v, 0) + 1
        majority = next((c for c, n in counts.items() if 2 * n > self.post.vote_windows), None)
        if majority is not None and majority != self._voted:
            self._voted, self._voted_since, self._voted_issued = majority, end_sample, False

        voted = self._voted
        if voted is None:
            return Decision(end_sample, stamp_s, name, prob, rejected, None, "none", False)
        command = self._commands[voted]
        new = (
            command not in ("none", "stop")
            and not self._voted_issued
            and end_sample - self._voted_since >= self._hold_samples
        )
        if new:
            self._voted_issued = True
        return Decision(
            end_sample, stamp_s, name, prob, rejected, self.class_names[voted], command, new
        )


class GestureDecoder:
    """Streaming classifier: push raw samples, get one Decision per completed window.

    Windows end at samples w, w + inc, w + 2 inc, ... counted from the first sample pushed.
    """

    def __init__(
        self,
        model: LdaModel,
        *,
        post: PostParams | None = None,
        command_map: Mapping[str, str] = DEFAULT_COMMAND_MAP,
        stream_params: FeatureParams | None = None,
        n_channels: int | None = None,
    ) -> None:
        fp = model.feature_params
        model.check_compatible(
            stream_params if stream_params is not None else fp,
            n_channels if n_channels is not None else fp.n_channels,
        )
        self.model = model
        self.post = PostProcessor(
            model.class_names, post=post, command_map=command_map, sample_rate_hz=fp.sample_rate_hz
        )
        self._params = fp
        self._buf = np.zeros((0, fp.n_channels), dtype=np.float64)
        self._n_total = 0  # samples pushed so far
        self._next_end = fp.window_samples  # exclusive end of the next window

    @property
    def n_samples_total(self) -> int:
        return self._n_total

    def push(self, samples: ArrayLike) -> list[Decision]:
        """samples: (n, C) raw EMG (integer or float) -> the decisions of the windows completed
        by them."""
        fp = self._params
        arr = np.asarray(samples)
        if arr.ndim != 2 or arr.shape[1] != fp.n_channels:
            raise ValueError(f"samples must be (n, {fp.n_channels}), got shape {arr.shape}")
        if arr.dtype.kind not in "iuf":
            raise ValueError(f"samples must be raw EMG values (integer or float), got {arr.dtype}")
        buf = np.concatenate([self._buf, arr.astype(np.float64)], axis=0)  # features are float64
        buf_start = self._n_total - self._buf.shape[0]  # absolute index of buf[0]
        self._n_total += arr.shape[0]
        w, inc = fp.window_samples, fp.increment_samples
        ends = np.arange(self._next_end, self._n_total + 1, inc)
        decisions: list[Decision] = []
        if ends.size:
            starts = ends - w - buf_start
            idx = starts[:, None] + np.arange(w)[None, :]
            wins = buf[idx]  # (m, w, C)
            proba = self.model.predict_proba(features(wins, fp))
            decisions = [self.post.step(p, int(e)) for p, e in zip(proba, ends, strict=True)]
            self._next_end = int(ends[-1]) + inc
        keep_from = self._next_end - w - buf_start  # first sample the next window needs
        self._buf = buf[max(keep_from, 0) :]
        return decisions


# ---------------------------------------------------------------- scores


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
