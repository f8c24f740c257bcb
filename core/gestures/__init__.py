"""Gesture recognition from raw sEMG: Hudgins features, a linear discriminant, live decisions.

Pipeline, one module a stage:
- `features`: overlapping windows over the raw stream and the Hudgins time-domain features
  (mean absolute value, zero crossings, slope sign changes, waveform length).
- `model`: `LdaModel`, linear discriminant analysis with a shrunk pooled covariance, class
  probabilities by softmax; portable, versioned JSON.
- `live`: `GestureDecoder`, streaming windows -> probabilities -> `PostProcessor` (rejection,
  majority vote, hold time; "stop" bypasses vote and hold).
- `evaluation`: confusion matrices and leave-one-group-out cross-validation.
- `params`: `GestureParams`, the config's [gestures] section.

The public names of every stage are importable from `core.gestures` itself.
"""

from __future__ import annotations

from core.gestures.evaluation import CrossValidation, confusion_matrix, cross_validate_groups
from core.gestures.features import (
    FEATURE_KINDS,
    FeatureParams,
    features,
    mean_absolute_value,
    slope_sign_changes,
    waveform_length,
    windows,
    zero_crossings,
)
from core.gestures.live import (
    COMMANDS,
    DEFAULT_COMMAND_MAP,
    Decision,
    GestureDecoder,
    PostParams,
    PostProcessor,
    check_command_map,
)
from core.gestures.model import FORMAT_VERSION, MODEL_KIND, LdaModel
from core.gestures.params import GestureParams

__all__ = [
    "COMMANDS",
    "DEFAULT_COMMAND_MAP",
    "FEATURE_KINDS",
    "FORMAT_VERSION",
    "MODEL_KIND",
    "CrossValidation",
    "Decision",
    "FeatureParams",
    "GestureDecoder",
    "GestureParams",
    "LdaModel",
    "PostParams",
    "PostProcessor",
    "check_command_map",
    "confusion_matrix",
    "cross_validate_groups",
    "features",
    "mean_absolute_value",
    "slope_sign_changes",
    "waveform_length",
    "windows",
    "zero_crossings",
]
