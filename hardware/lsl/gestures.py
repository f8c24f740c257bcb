"""`--gestures lsl[:QUERY]`: the trainable classifier on an LSL stream's raw EMG.

The stream is read by its own inlet (`LslEmgSource`), so `--emg lsl` and `--gestures lsl` may
name the same stream: LSL serves every inlet all the samples. The classifier is
`hardware.classifier_source.ClassifierGestureSource`, as on the Myo path; a model must match the
stream's rate, units and channels (labels map channels by name), which can only be checked once
the stream is resolved: open() first, then `set_model` (a mismatch is a ValueError, one line).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

from core.gestures import DEFAULT_COMMAND_MAP, PostParams
from hardware.classifier_source import ClassifierGestureSource
from hardware.lsl.inlet import LslEmgSource


def lsl_classifier_source(
    query: str = "",
    *,
    clock: Callable[[], float] = time.monotonic,
    post: PostParams | None = None,
    command_map: Mapping[str, str] = DEFAULT_COMMAND_MAP,
    resolve_timeout_s: float = 5.0,
) -> ClassifierGestureSource:
    """A gesture source that classifies the EMG of the LSL stream `query` (not opened; its
    open() resolves the stream, its close() releases it)."""
    emg = LslEmgSource(
        query,
        clock=clock,
        name=f"lsl:{query}" if query else "lsl",
        resolve_timeout_s=resolve_timeout_s,
    )
    source = ClassifierGestureSource(
        emg,
        post=post,
        command_map=command_map,
        name=f"{emg.name} classifier",
        open_emg=True,
    )
    return source
