"""The trainable classifier as a live gesture source.

`ClassifierGestureSource` wraps the gesture arm's raw EMG (any `EmgSource`: a Myo driver's
`read_emg`, or the simulated gesture arm) and is itself a `GestureSource`: every
`read_gestures(now_s)` reads the EMG that arrived since the previous call, runs it through
`core.gestures.GestureDecoder` (windows -> Hudgins features -> LDA probabilities -> rejection,
majority vote, hold time) and returns a `GestureEvent` with origin CLASSIFIER for each command
the post-processor issues. The event carries the `Gesture` whose loop command is the class's
command (a class named "thumbs_up" mapped to "forward" arrives as FIST), stamped at the loop-clock
time of the last sample of the window that issued it.

- No model: the EMG is still read (so the armband's buffer never fills) and nothing is issued.
- `set_model` swaps the model from any thread (validated against the stream's channel count and
  sample rate first; a mismatch raises ValueError and keeps the old one). The decoder restarts:
  the first decision needs a full window.
- A gap in the EMG stamps (a stall, a reconnect) longer than `gap_s` restarts the decoder, so no
  window spans the gap and no vote or hold carries over it.
- Capture (the console's training flow): between `start_capture` and `stop_capture` every chunk
  read is also kept for `drain_capture`, and no direction is issued (recording a fist must not
  drive the robot forward); a stop still is (stopping is never suppressed). Decisions are still
  computed for the page's live readout.

The loop decides which sources it listens to (app.loop.SetGestureSource); this source does not
know whether it is selected.
"""

from __future__ import annotations

import itertools
import math
import threading
from collections.abc import Mapping
from typing import cast

import numpy as np

from core.command import Command, command_for_gesture
from core.emg_stream import fit_classifier_to_stream
from core.gestures import (
    DEFAULT_COMMAND_MAP,
    Decision,
    FeatureParams,
    GestureDecoder,
    LdaModel,
    PostParams,
    check_command_map,
)
from core.types import EmgChunk, EmgSamples, Gesture, GestureEvent, GestureOrigin
from hardware.interfaces import EmgSource
from hardware.stream_info import emg_stream_info

COMMAND_GESTURE: Mapping[str, Gesture] = {
    cmd.value: next(g for g in Gesture if command_for_gesture(g) is cmd) for cmd in Command
}
"""The gesture the loop turns into each command ("forward" -> FIST, "stop" -> DOUBLE_TAP...)."""

DEFAULT_GAP_S = 0.1
CAPTURE_MAX_S = 900.0  # a forgotten capture stops growing after this much EMG


class ClassifierGestureSource:
    """`GestureSource` over an `EmgSource` (see the module docstring).

    open_emg: open() / close() also open and close the wrapped source (False when the rig or
    another owner manages it); n_channels: the stream's channel count (a model must match it).
    last_sample_s is the wrapped source's: a silent arm is stale.
    """

    def __init__(
        self,
        emg: EmgSource,
        *,
        model: LdaModel | None = None,
        post: PostParams | None = None,
        command_map: Mapping[str, str] = DEFAULT_COMMAND_MAP,
        name: str = "classifier",
        open_emg: bool = False,
        gap_s: float = DEFAULT_GAP_S,
        n_channels: int = 8,
    ) -> None:
        if not (math.isfinite(gap_s) and gap_s > 0.0):
            raise ValueError(f"gap_s must be finite and > 0, got {gap_s}")
        self.emg = emg
        self.name = name
        self.post = post if post is not None else PostParams()
        self._command_map = check_command_map(command_map)
        self._open_emg = open_emg
        self._gap_s = float(gap_s)
        self.n_channels = n_channels
        self._lock = threading.Lock()
        self._model: LdaModel | None = None
        self._decoder: GestureDecoder | None = None
        self._last_stamp_s: float | None = None
        self._last_decision: Decision | None = None
        self._columns: np.ndarray | None = None  # stream columns in the model's order (None: all)
        self._capturing = False
        self._captured: list[EmgChunk] = []
        self._captured_n = 0
        if model is not None:
            self.set_model(model)

    # -- device ----------------------------------------------------------------------------

    def open(self) -> None:
        if self._open_emg:
            self.emg.open()

    def close(self) -> None:
        if self._open_emg:
            self.emg.close()

    def last_sample_s(self) -> float | None:
        return self.emg.last_sample_s()

    # -- model -----------------------------------------------------------------------------

    @property
    def model(self) -> LdaModel | None:
        with self._lock:
            return self._model

    @property
    def last_decision(self) -> Decision | None:
        """The newest window's decision (class, probability, vote), for a live readout."""
        with self._lock:
            return self._last_decision

    def _stream_params(self, model: LdaModel) -> tuple[FeatureParams, np.ndarray | None]:
        """The stream's feature settings for `model` and the stream columns to feed it in the
        model's channel order (None: all, as they come). ValueError, one line, if the stream's
        rate, units or channels do not fit the model."""
        stream = emg_stream_info(self.emg, n_channels=self.n_channels)
        fp, columns = fit_classifier_to_stream(model.feature_params, stream)
        identity = columns.shape[0] == stream.n_channels and bool(
            np.all(columns == np.arange(stream.n_channels))
        )
        return fp, None if identity else columns

    def set_model(
        self,
        model: LdaModel | None,
        *,
        post: PostParams | None = None,
        command_map: Mapping[str, str] | None = None,
    ) -> None:
        """Use `model` from the next read (None: issue nothing). ValueError, old model kept, if
        its settings do not fit the stream."""
        new_post = post if post is not None else self.post
        cmap = check_command_map(command_map) if command_map is not None else self._command_map
        decoder = None
        columns = None
        if model is not None:
            stream_params, columns = self._stream_params(model)
            decoder = GestureDecoder(
                model,
                post=new_post,
                command_map=cmap,
                stream_params=stream_params,
                n_channels=model.n_channels,
            )
        with self._lock:
            self._model, self._decoder, self._columns = model, decoder, columns
            self.post, self._command_map = new_post, cmap
            self._last_decision = None

    # -- capture (training) ------------------------------------------------------------------

    def start_capture(self) -> None:
        """Keep every chunk read from now on (and issue no directions) until stop_capture."""
        with self._lock:
            self._capturing = True
            self._captured, self._captured_n = [], 0

    def drain_capture(self) -> EmgChunk:
        """The captured EMG since the previous drain, as one chunk (possibly empty)."""
        with self._lock:
            chunks, self._captured, self._captured_n = self._captured, [], 0
        if not chunks:
            return EmgChunk.empty()
        return EmgChunk(
            np.concatenate([c.stamps_s for c in chunks]),
            cast(EmgSamples, np.concatenate([c.samples for c in chunks])),
        )

    def stop_capture(self) -> None:
        with self._lock:
            self._capturing = False
            self._captured, self._captured_n = [], 0

    @property
    def capturing(self) -> bool:
        with self._lock:
            return self._capturing

    # -- the poll ----------------------------------------------------------------------------

    def read_gestures(self, now_s: float) -> list[GestureEvent]:
        chunk = self.emg.read_emg(now_s)
        if len(chunk) == 0:
            return []
        with self._lock:
            decoder = self._decoder
            capturing = self._capturing
            if capturing:
                rate = getattr(self.emg, "sample_rate_hz", 200.0)
                if self._captured_n < CAPTURE_MAX_S * rate:
                    self._captured.append(chunk)
                    self._captured_n += len(chunk)
            last = self._last_stamp_s
            self._last_stamp_s = float(chunk.stamps_s[-1])
            columns = self._columns
        if decoder is None:
            return []
        stamps = chunk.stamps_s
        samples = chunk.samples if columns is None else chunk.samples[:, columns]
        # no window spans a gap: restart at a gap before this chunk and at each one inside it
        restart_first = last is not None and float(stamps[0]) - last > self._gap_s
        inner = np.flatnonzero(np.diff(stamps) > self._gap_s) + 1
        bounds = [0, *inner.tolist(), len(chunk)]
        events: list[GestureEvent] = []
        for j, (lo, hi) in enumerate(itertools.pairwise(bounds)):
            if j > 0 or restart_first:
                decoder = self._restart(decoder)
            first_abs = decoder.n_samples_total
            decisions = decoder.push(samples[lo:hi])
            for d in decisions:
                if d.new_command and (d.command == "stop" or not capturing):
                    stamp = float(stamps[lo + d.end_sample - 1 - first_abs])
                    gesture = COMMAND_GESTURE[d.command]
                    events.append(GestureEvent(stamp, gesture, GestureOrigin.CLASSIFIER))
            if decisions:
                with self._lock:
                    if self._decoder is decoder:
                        self._last_decision = decisions[-1]
        return events

    def _restart(self, old: GestureDecoder) -> GestureDecoder:
        """A fresh decoder on the same model (after a gap in the stream)."""
        with self._lock:
            if self._decoder is not old or self._model is None:
                return old if self._decoder is None else self._decoder
            model = self._model
            fresh = GestureDecoder(
                model,
                post=self.post,
                command_map=self._command_map,
                stream_params=self._stream_params(model)[0],
                n_channels=model.n_channels,
            )
            self._decoder = fresh
            return fresh
