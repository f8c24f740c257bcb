"""`semg gestures train|eval`: fit the gesture classifier on class folders and score it.

    semg gestures train ROOT... [--include GLOB] [--window-ms MS] [--increment-ms MS] --out MODEL
    semg gestures eval MODEL ROOT... [--include GLOB] [--json]

ROOT holds class folders `<class>/<anything>.csv` (8 integer columns, no header, 200 Hz unless
--rate-hz says otherwise). --include keeps only files whose name matches the glob (e.g.
'trial[1-3]_*'). The model file records the rate, channel count, labels and units it was trained
on; eval, and live use, refuse a stream that differs (no resampling).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from app.emg_csv import N_CHANNELS, load_class_folders
from app.errors import UserError
from app.gesture_models import evaluate, fit_model, load_model, write_json_atomic
from core.emg_stream import EmgStreamInfo, EmgUnits, feature_params_ms, fit_classifier_to_stream
from core.gestures import FeatureParams, PostParams

# ---------------------------------------------------------------- train


def _csv_stream(rate_hz: float) -> EmgStreamInfo:
    """The stream the CSV recordings are: 8 unlabelled channels of int8 counts at rate_hz."""
    try:
        return EmgStreamInfo(sample_rate_hz=rate_hz, n_channels=N_CHANNELS, units=EmgUnits.COUNTS)
    except ValueError as err:
        raise UserError(f"gestures: --rate-hz: {err}") from None


def run_train(args: argparse.Namespace) -> int:
    stream = _csv_stream(args.rate_hz)
    try:
        params = feature_params_ms(
            window_ms=args.window_ms,
            increment_ms=args.increment_ms,
            stream=stream,
            zc_threshold=args.zc_threshold,
            ssc_threshold=args.ssc_threshold,
        )
        if args.window_samples is not None or args.increment_samples is not None:
            params = replace(
                params,
                window_samples=args.window_samples or params.window_samples,
                increment_samples=args.increment_samples or params.increment_samples,
            )
    except ValueError as err:
        raise UserError(f"gestures train: {err}") from None
    if args.shrinkage is not None and not 0.0 <= args.shrinkage <= 1.0:
        raise UserError(f"gestures train: --shrinkage must be in [0, 1], got {args.shrinkage}")
    recordings = load_class_folders(
        args.roots, include=args.include, n_channels=N_CHANNELS, min_rows=params.window_samples
    )
    class_names = sorted({r.class_name for r in recordings})
    if len(class_names) < 2:
        raise UserError(f"gestures train: need >= 2 class folders, found {class_names}")
    model, train_acc = fit_model(
        recordings,
        class_names,
        params=params,
        shrinkage=args.shrinkage,
        training={
            "roots": [str(r) for r in args.roots],
            "include": args.include,
            "n_files": len(recordings),
        },
    )
    write_json_atomic(args.out, model.to_dict())
    print(
        f"trained {len(class_names)} classes ({', '.join(class_names)}) on "
        f"{len(recordings)} files, {model.training['n_windows']} windows; "
        f"shrinkage {model.shrinkage:.4f}; "
        f"training accuracy {100 * train_acc:.2f} %; wrote {args.out}"
    )
    return 0


# ---------------------------------------------------------------- eval


def _print_report(result: dict[str, Any]) -> None:
    classes: list[str] = result["classes"]
    print(
        f"{result['n_windows']} windows from {result['n_files']} files: "
        f"accuracy {100 * result['accuracy']:.2f} %, "
        f"balanced accuracy {100 * result['balanced_accuracy']:.2f} %, "
        f"rejected (p < {result['reject_below']}) {100 * result['rejected_fraction']:.2f} %"
    )
    width = max(len(c) for c in classes)

    def pct(v: float | None) -> str:
        return "   -  " if v is None else f"{100 * v:6.2f}"

    print(f"{'class':<{width}}  precision  recall  windows")
    for name in classes:
        pc = result["per_class"][name]
        print(
            f"{name:<{width}}  {pct(pc['precision'])} %  {pct(pc['recall'])} %  {pc['n_windows']}"
        )
    print("confusion (rows true, columns predicted):")
    print(" " * width + "  " + " ".join(f"{c[:8]:>8}" for c in classes))
    for name, row in zip(classes, result["confusion"], strict=True):
        print(f"{name:<{width}}  " + " ".join(f"{v:>8d}" for v in row))
    print(
        f"one live classification step: median {result['latency_ms_median']:.3f} ms, "
        f"95th percentile {result['latency_ms_p95']:.3f} ms"
    )


def run_eval(args: argparse.Namespace) -> int:
    model = load_model(args.model)
    try:
        fit_classifier_to_stream(model.feature_params, _csv_stream(args.rate_hz))
    except ValueError as err:
        raise UserError(f"{args.model}: {err}") from None
    if not 0.0 <= args.reject_below <= 1.0:
        raise UserError(f"gestures eval: --reject-below must be in [0, 1], got {args.reject_below}")
    recordings = load_class_folders(
        args.roots,
        include=args.include,
        n_channels=N_CHANNELS,
        min_rows=model.feature_params.window_samples,
    )
    result = evaluate(model, recordings, reject_below=args.reject_below)
    if args.json:
        json.dump(result, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        _print_report(result)
    return 0


# ---------------------------------------------------------------- parser


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def add_parser(subparsers: Any) -> None:
    defaults = FeatureParams()
    parser = subparsers.add_parser(
        "gestures", help="train / evaluate the sEMG gesture classifier", description=__doc__
    )
    sub = parser.add_subparsers(dest="gestures_command", required=True, metavar="{train,eval}")

    train = sub.add_parser("train", help="fit an LDA model on class folders of CSV recordings")
    train.add_argument("roots", nargs="+", type=Path, metavar="ROOT")
    train.add_argument("--include", metavar="GLOB", help="only files whose name matches GLOB")
    train.add_argument("--out", type=Path, required=True, metavar="MODEL", help="model JSON")
    train.add_argument(
        "--window-ms", type=_finite_float, default=250.0, help="window length (default 250 ms)"
    )
    train.add_argument(
        "--increment-ms", type=_finite_float, default=50.0, help="window step (default 50 ms)"
    )
    train.add_argument(
        "--window-samples", type=int, default=None, help="window in samples (overrides ms)"
    )
    train.add_argument(
        "--increment-samples", type=int, default=None, help="step in samples (overrides ms)"
    )
    train.add_argument(
        "--rate-hz",
        type=_finite_float,
        default=defaults.sample_rate_hz,
        help="the recordings' sample rate (default 200, the Myo's)",
    )
    train.add_argument("--zc-threshold", type=_finite_float, default=defaults.zc_threshold)
    train.add_argument("--ssc-threshold", type=_finite_float, default=defaults.ssc_threshold)
    train.add_argument(
        "--shrinkage",
        type=_finite_float,
        default=None,
        help="covariance shrinkage in [0, 1] (default: Ledoit-Wolf)",
    )
    train.set_defaults(func=run_train)

    ev = sub.add_parser("eval", help="score a model on class folders of CSV recordings")
    ev.add_argument("model", type=Path, metavar="MODEL")
    ev.add_argument("roots", nargs="+", type=Path, metavar="ROOT")
    ev.add_argument("--include", metavar="GLOB", help="only files whose name matches GLOB")
    ev.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ev.add_argument(
        "--rate-hz",
        type=_finite_float,
        default=defaults.sample_rate_hz,
        help="the recordings' sample rate (default 200); a model of another rate is refused",
    )
    ev.add_argument(
        "--reject-below", type=_finite_float, default=PostParams().reject_below, metavar="P"
    )
    ev.set_defaults(func=run_eval)
