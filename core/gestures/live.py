"""Live decisions: streaming windows -> probabilities -> rejection, majority vote, hold.

`GestureDecoder` turns pushed raw samples into one `Decision` per completed window through a
`PostProcessor`: rejection below a probability, majority vote over the last windows, a hold time
before a new direction command. Classes mapped to "stop" bypass vote and hold.

Classes are names chosen at training time; commands are plain strings (see COMMANDS) so this
package does not depend on the console's command enum.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from numpy.typing import ArrayLike

from core.gestures.features import FeatureParams, features
from core.gestures.model import LdaModel
from core.params import check_params, param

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


@dataclass(frozen=True, slots=True)
class PostParams:
    """Live post-processing. A class needs a strict majority of the last vote_windows windows;
    a direction class must stay the voted class for hold_s before its command is issued."""

    reject_below: float = param(0.6, ge=0.0, le=1.0, doc="below this probability: abstain")
    vote_windows: int = param(5, ge=1, le=100, unit="windows", doc="length of the majority vote")
    hold_s: float = param(0.3, ge=0.0, le=3600.0, unit="s", doc="a direction holds this long")

    def __post_init__(self) -> None:
        check_params(self)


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
