"""The console's "Train gestures" flow and the gesture-source selector.

Screen-guided training in the manner of LibEMG: for each of M repetitions, for each class, the page
shows "get ready: FIST" with a countdown (prepare_s), then "hold FIST" with a countdown (hold_s)
and a progress bar over the whole session. The gesture arm's raw EMG is captured by the loop's
`ClassifierGestureSource` (which issues no commands while it captures), sliced by the samples'
own loop-clock stamps into one recording per hold (the first discard_s of each hold dropped: the
reaction time), and written in the class-folder layout `semg gestures train` reads:
`<sessions_dir>/<session>/<class>/rep<k>.csv` (8 integer columns, no header, 200 Hz), beside the
trained `model.json`. Session and class names are plain names ([a-z0-9_-]); a path that would
resolve outside sessions_dir is refused. The page then shows the leave-one-repetition-out
cross-validated window accuracy and its confusion matrix; "Use this model" hands the model to
the classifier source and switches the loop's gesture source to the classifier.

In demo mode the simulated gesture arm (app.simrig.SimRig.set_gesture_arm) performs what the
"demo arm performs" dropdown says: "follow the prompts" performs each prompted class during its
hold (and rests otherwise), or one fixed gesture, e.g. fist to drive forward with the classifier.
A class whose name is not one of the simulated gestures (rest, fist, fingers_spread, wave_in,
wave_out, double_tap) is performed as rest. The simulated classes are far apart, so the demo's
accuracy says nothing about a real arm (`semg gestures eval` scores real recordings).

Threads: viser callbacks only change this panel's state under its lock and post loop actions;
one panel thread (10 Hz) moves the session along, updates the panel's own GUI elements and hands
rig commands to the loop thread (`LoopRunner.call_in_loop`). A backend rebuild (robot reset, new
scenario) cancels a running session and re-installs the model and the gesture source in use. The
thread ends with `stop()`, or once the loop has stopped running for 3 s (the console stopped).
"""

from __future__ import annotations

import html
import logging
import math
import os
import re
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import viser
from numpy.typing import NDArray

from app.console.actions import ConsoleActions
from app.console.runner import LoopRunner
from app.gesture_models import write_json_atomic
from app.loop import GestureSourceMode, SetGestureSource
from core.gestures import (
    CrossValidation,
    FeatureParams,
    LdaModel,
    cross_validate_groups,
    features,
    windows,
)
from core.types import EmgChunk, Gesture
from hardware.classifier_source import ClassifierGestureSource

log = logging.getLogger(__name__)

NAME_RE = re.compile(r"^[a-z0-9][a-z0-9_-]{0,39}$")
DEFAULT_CLASSES = ("rest", "fist", "fingers_spread", "wave_in", "wave_out")
FOLLOW_PROMPTS = "follow the prompts"
PANEL_PERIOD_S = 0.1
STOPPED_EXIT_S = 3.0
LATE_SAMPLES_S = 1.0  # a finished session waits this long for the last samples, then trains


class TrainingError(ValueError):
    """A plan, a name or a recording the flow cannot use; the message is shown on the page."""


def default_sessions_dir() -> Path:
    """$SEMG_SESSIONS_DIR, else $XDG_DATA_HOME/semg/sessions (~/.local/share/semg/sessions)."""
    env = os.environ.get("SEMG_SESSIONS_DIR")
    if env:
        return Path(env)
    data = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(data) / "semg" / "sessions"


def check_name(what: str, name: str) -> str:
    if not NAME_RE.match(name):
        raise TrainingError(
            f"{what} {name!r}: expected 1-40 of a-z 0-9 _ - (starting with a letter or digit)"
        )
    return name


def parse_classes(text: str) -> tuple[str, ...]:
    """'rest, fist wave_in' -> ('rest', 'fist', 'wave_in'); names checked, duplicates refused."""
    names = tuple(n for n in re.split(r"[,\s]+", text.strip().lower()) if n)
    for n in names:
        check_name("class", n)
    if len(set(names)) != len(names):
        raise TrainingError(f"classes: each class once, got {', '.join(names)}")
    if len(names) < 2:
        raise TrainingError(f"classes: need at least 2, got {', '.join(names) or 'none'}")
    return names


# ---------------------------------------------------------------- the plan


@dataclass(frozen=True, slots=True)
class Step:
    """One prompt: times relative to the session start."""

    index: int
    rep: int  # 1-based
    class_name: str
    hold_start_s: float
    hold_end_s: float


@dataclass(frozen=True, slots=True)
class TrainingPlan:
    """Every rep prompts every class once, in order: prepare_s of "get ready", hold_s of "hold".
    The first discard_s of each hold is not used. Needs >= 2 repetitions (leave one out) and a
    usable hold of >= two windows."""

    classes: tuple[str, ...] = DEFAULT_CLASSES
    hold_s: float = 3.0
    reps: int = 3
    prepare_s: float = 2.0
    discard_s: float = 0.25
    feature_params: FeatureParams = field(default_factory=FeatureParams)

    def __post_init__(self) -> None:
        if len(self.classes) < 2 or len(set(self.classes)) != len(self.classes):
            raise TrainingError(f"classes: need >= 2 distinct names, got {list(self.classes)}")
        for n in self.classes:
            check_name("class", n)
        if isinstance(self.reps, bool) or not isinstance(self.reps, int) or self.reps < 2:
            raise TrainingError(f"repetitions: expected an integer >= 2, got {self.reps!r}")
        if self.reps > 20:
            raise TrainingError(f"repetitions: expected <= 20, got {self.reps}")
        if not (math.isfinite(self.prepare_s) and 0.0 <= self.prepare_s <= 30.0):
            raise TrainingError(f"get ready (s): expected 0 .. 30, got {self.prepare_s}")
        if not (math.isfinite(self.discard_s) and self.discard_s >= 0.0):
            raise TrainingError(f"discard_s: expected >= 0, got {self.discard_s}")
        fp = self.feature_params
        min_hold = self.discard_s + (fp.window_samples + fp.increment_samples) / fp.sample_rate_hz
        if not (math.isfinite(self.hold_s) and min_hold <= self.hold_s <= 60.0):
            raise TrainingError(
                f"hold (s): expected {min_hold:g} .. 60 (two windows after the first "
                f"{self.discard_s:g} s), got {self.hold_s}"
            )

    @property
    def step_s(self) -> float:
        return self.prepare_s + self.hold_s

    @property
    def total_s(self) -> float:
        return self.step_s * self.reps * len(self.classes)

    def steps(self) -> tuple[Step, ...]:
        out = []
        for r in range(self.reps):
            for c, name in enumerate(self.classes):
                i = r * len(self.classes) + c
                t = i * self.step_s
                out.append(Step(i, r + 1, name, t + self.prepare_s, t + self.step_s))
        return tuple(out)


@dataclass(frozen=True, slots=True)
class Phase:
    """What the page shows at one instant. kind: "prepare", "hold" or "done"; remaining_s of the
    current prompt; progress over the whole session in [0, 1]."""

    kind: str
    step: Step | None
    n_steps: int
    remaining_s: float
    progress: float

    def prompt(self) -> str:
        if self.step is None:
            return "done: training the model"
        word = self.step.class_name.replace("_", " ").upper()
        n = f"{self.step.index + 1}/{self.n_steps}"
        if self.kind == "prepare":
            return f"get ready: {word} in {self.remaining_s:.1f} s ({n})"
        return f"hold {word}: {self.remaining_s:.1f} s ({n})"


def phase_at(plan: TrainingPlan, elapsed_s: float) -> Phase:
    """The prompt `elapsed_s` after the session started (before 0: the first get-ready)."""
    steps = plan.steps()
    t = max(0.0, elapsed_s)
    progress = min(1.0, t / plan.total_s)
    if t >= plan.total_s:
        return Phase("done", None, len(steps), 0.0, 1.0)
    step = steps[min(int(t // plan.step_s), len(steps) - 1)]
    if t < step.hold_start_s:
        return Phase("prepare", step, len(steps), step.hold_start_s - t, progress)
    return Phase("hold", step, len(steps), step.hold_end_s - t, progress)


# ---------------------------------------------------------------- the session


class TrainingSession:
    """Captured EMG (loop-clock stamps) against a plan that started at start_s (loop clock)."""

    def __init__(self, plan: TrainingPlan, start_s: float) -> None:
        self.plan = plan
        self.start_s = float(start_s)
        self._stamps: list[NDArray[np.float64]] = []
        self._samples: list[NDArray[np.int16]] = []
        self.last_stamp_s = -math.inf

    @property
    def end_s(self) -> float:
        return self.start_s + self.plan.total_s

    def phase(self, now_s: float) -> Phase:
        return phase_at(self.plan, now_s - self.start_s)

    def add(self, chunk: EmgChunk) -> None:
        if len(chunk):
            self._stamps.append(np.asarray(chunk.stamps_s, dtype=np.float64))
            self._samples.append(np.asarray(chunk.samples, dtype=np.int16))
            self.last_stamp_s = max(self.last_stamp_s, float(chunk.stamps_s[-1]))

    def complete(self, now_s: float) -> bool:
        """All samples of the last hold are in (or the arm stayed silent for LATE_SAMPLES_S)."""
        return self.last_stamp_s >= self.end_s or now_s >= self.end_s + LATE_SAMPLES_S

    def segments(self) -> list[tuple[Step, NDArray[np.int16]]]:
        """Each hold's samples with stamps in [hold start + discard_s, hold end), in plan order."""
        if self._stamps:
            stamps = np.concatenate(self._stamps)
            samples = np.concatenate(self._samples)
        else:
            stamps = np.zeros(0)
            samples = np.zeros((0, self.plan.feature_params.n_channels), dtype=np.int16)
        out = []
        for step in self.plan.steps():
            lo = self.start_s + step.hold_start_s + self.plan.discard_s
            hi = self.start_s + step.hold_end_s
            keep = (stamps >= lo - 1e-9) & (stamps < hi - 1e-9)
            out.append((step, samples[keep]))
        return out


@dataclass(frozen=True, slots=True, eq=False)
class TrainingResult:
    model: LdaModel
    cv: CrossValidation
    root: Path
    model_path: Path
    files: tuple[Path, ...]
    windows_per_class: dict[str, int]


def train_segments(
    segments: Sequence[tuple[Step, NDArray[np.int16]]], plan: TrainingPlan
) -> tuple[LdaModel, CrossValidation, dict[str, int]]:
    """Windows of every hold (never across holds), labelled by class and grouped by repetition:
    the model on all of them and the leave-one-repetition-out cross-validation."""
    fp = plan.feature_params
    index = {name: i for i, name in enumerate(plan.classes)}
    xs, ys, gs = [], [], []
    for step, samples in segments:
        if samples.shape[0] < fp.window_samples:
            raise TrainingError(
                f"{step.class_name} rep {step.rep}: {samples.shape[0]} samples recorded, fewer "
                f"than one window ({fp.window_samples}); was the gesture arm streaming?"
            )
        f = features(windows(samples, fp), fp)
        xs.append(f)
        ys.append(np.full(f.shape[0], index[step.class_name], dtype=np.int64))
        gs.append(np.full(f.shape[0], step.rep, dtype=np.int64))
    x, y, g = np.concatenate(xs), np.concatenate(ys), np.concatenate(gs)
    counts = {name: int(np.sum(y == i)) for i, name in enumerate(plan.classes)}
    try:
        cv = cross_validate_groups(x, y, groups=g, class_names=plan.classes, feature_params=fp)
        model = LdaModel.fit(
            x,
            y,
            class_names=plan.classes,
            feature_params=fp,
            training={
                "source": "console training",
                "hold_s": plan.hold_s,
                "reps": plan.reps,
                "discard_s": plan.discard_s,
                "n_windows": int(x.shape[0]),
                "windows_per_class": counts,
                "cv_accuracy_loro": cv.accuracy,
                "cv_confusion": cv.confusion.tolist(),
            },
        )
    except ValueError as err:
        raise TrainingError(f"training failed: {err}") from None
    return model, cv, counts


def session_root(sessions_dir: Path, name: str) -> Path:
    """A new folder `sessions_dir/name` (name checked; `-2`, `-3`, ... if it exists), never
    outside sessions_dir."""
    check_name("session", name)
    base = sessions_dir.resolve()
    root = base / name
    k = 2
    while root.exists():
        root = base / f"{name}-{k}"
        k += 1
    if not root.resolve().is_relative_to(base):
        raise TrainingError(f"session {name!r}: resolves outside {base}")
    return root


def write_session(
    sessions_dir: Path,
    *,
    name: str,
    segments: Sequence[tuple[Step, NDArray[np.int16]]],
    model: LdaModel,
) -> tuple[Path, Path, tuple[Path, ...]]:
    """<root>/<class>/rep<k>.csv for every hold and <root>/model.json -> (root, model, csvs)."""
    try:
        sessions_dir.mkdir(parents=True, exist_ok=True)
        root = session_root(sessions_dir, name)
        files = []
        for step, samples in segments:
            folder = root / check_name("class", step.class_name)
            path = folder / f"rep{step.rep}.csv"
            if not path.resolve().is_relative_to(root.resolve()):
                raise TrainingError(f"{path}: outside the session folder {root}")
            folder.mkdir(parents=True, exist_ok=True)
            np.savetxt(path, samples, fmt="%d", delimiter=",")
            files.append(path)
        model_path = root / "model.json"
        write_json_atomic(model_path, model.to_dict())
    except OSError as err:
        raise TrainingError(f"cannot write the session under {sessions_dir}: {err}") from None
    return root, model_path, tuple(files)


def finish_session(session: TrainingSession, *, sessions_dir: Path, name: str) -> TrainingResult:
    segments = session.segments()
    model, cv, counts = train_segments(segments, session.plan)
    root, model_path, files = write_session(sessions_dir, name=name, segments=segments, model=model)
    return TrainingResult(model, cv, root, model_path, files, counts)


# ---------------------------------------------------------------- html


def prompt_html(phase: Phase | None, message: str = "") -> str:
    if phase is None:
        text = message or "press Train gestures to start"
        return f'<div id="semg-training-prompt" data-phase="idle">{html.escape(text)}</div>'
    cls = phase.step.class_name if phase.step is not None else ""
    size = "1.4em" if phase.kind == "hold" else "1.1em"
    return (
        f'<div id="semg-training-prompt" data-phase="{phase.kind}" data-class="{cls}" '
        f'data-remaining="{phase.remaining_s:.2f}" style="font-size:{size}"><b>'
        f"{html.escape(phase.prompt())}</b></div>"
    )


def result_html(result: TrainingResult | None, error: str = "") -> str:
    if error:
        return (
            f'<div id="semg-training-result" data-accuracy="" data-error="1" style="color:#c92a2a">'
            f"{html.escape(error)}</div>"
        )
    if result is None:
        return '<div id="semg-training-result" data-accuracy=""></div>'
    cv = result.cv
    names = cv.class_names
    head = "".join(f"<th>{html.escape(n)}</th>" for n in names)
    rows = []
    for i, n in enumerate(names):
        cells = []
        for j in range(len(names)):
            v = int(cv.confusion[i, j])
            style = ' style="font-weight:bold"' if i == j else ""
            cells.append(f"<td{style}>{v}</td>")
        rows.append(f"<tr><th>{html.escape(n)}</th>{''.join(cells)}</tr>")
    return (
        f'<div id="semg-training-result" data-accuracy="{cv.accuracy:.4f}" '
        f'data-balanced-accuracy="{cv.balanced_accuracy:.4f}" data-classes="{",".join(names)}" '
        f'data-windows="{cv.n_windows}">cross-validated accuracy (leave one repetition out) '
        f"<b>{100 * cv.accuracy:.1f} %</b>, balanced {100 * cv.balanced_accuracy:.1f} %, "
        f"{cv.n_windows} windows"
        f'<table id="semg-training-confusion" style="font-size:0.8em">'
        f"<tr><th>true \\ predicted</th>{head}</tr>{''.join(rows)}</table>"
        f'<div style="font-size:0.75em">saved to {html.escape(str(result.root))}</div></div>'
    )


def classifier_html(source: ClassifierGestureSource | None, mode: GestureSourceMode) -> str:
    if source is None:
        return '<div id="semg-classifier" data-model="" data-class="">no gesture-arm EMG</div>'
    model = source.model
    if model is None:
        return (
            f'<div id="semg-classifier" data-model="" data-class="" data-mode="{mode.value}">'
            "classifier: no model yet</div>"
        )
    d = source.last_decision
    live = (
        ""
        if d is None
        else f" &middot; sees <b>{html.escape(d.class_name)}</b> ({d.probability:.2f})"
        + (" rejected" if d.rejected else "")
    )
    return (
        f'<div id="semg-classifier" data-model="{",".join(model.class_names)}" '
        f'data-class="{"" if d is None else html.escape(d.class_name)}" '
        f'data-mode="{mode.value}">classifier: {len(model.class_names)} classes{live}</div>'
    )


# ---------------------------------------------------------------- the panel


def find_classifier(runner: LoopRunner) -> ClassifierGestureSource | None:
    for source in runner.loop.gesture_sources:
        if isinstance(source, ClassifierGestureSource):
            return source
    return None


class TrainingPanel:
    """The "Gestures" folder of the page (shared elements; actions are lease-checked)."""

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        actions: ConsoleActions,
        runner: Callable[[], LoopRunner],
        order: float = 33.0,
        sessions_dir: Path | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.server = server
        self.actions = actions
        self._runner = runner
        self.sessions_dir = sessions_dir if sessions_dir is not None else default_sessions_dir()
        self._clock = clock
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._session: TrainingSession | None = None
        self._session_name = ""
        self._session_source: ClassifierGestureSource | None = None
        self.result: TrainingResult | None = None
        self._active_model: LdaModel | None = None
        self._mode = GestureSourceMode.ARMBAND
        self._seen_mode: GestureSourceMode | None = None
        self._perform = FOLLOW_PROMPTS
        self._arm_applied: tuple[int, Gesture] | None = None
        self._last_runner: LoopRunner | None = None
        self._shown: dict[str, Any] = {}
        gui = server.gui
        with gui.add_folder("Gestures", order=order, expand_by_default=True):
            self.source = gui.add_dropdown(
                "gesture source",
                [m.value for m in GestureSourceMode],
                initial_value=self._mode.value,
                order=order + 0.01,
                hint="which device sets the direction; Stop and E-STOP always work",
            )
            self.status = gui.add_html(classifier_html(None, self._mode), order=order + 0.02)
            self.classes = gui.add_text("classes", ", ".join(DEFAULT_CLASSES), order=order + 0.03)
            self.hold = gui.add_number(
                "hold (s)", 3.0, min=0.5, max=60.0, step=0.1, order=order + 0.04
            )
            self.reps = gui.add_number("repetitions", 3, min=2, max=20, step=1, order=order + 0.05)
            self.prepare = gui.add_number(
                "get ready (s)", 2.0, min=0.0, max=30.0, step=0.1, order=order + 0.06
            )
            self.train = gui.add_button("Train gestures", color="teal", order=order + 0.07)
            self.cancel = gui.add_button(
                "Cancel training", color="gray", order=order + 0.08, visible=False
            )
            self.prompt = gui.add_html(prompt_html(None), order=order + 0.09)
            self.progress = gui.add_progress_bar(0.0, color="teal", order=order + 0.10)
            self.result_view = gui.add_html(result_html(None), order=order + 0.11)
            self.use = gui.add_button(
                "Use this model", color="blue", order=order + 0.12, disabled=True
            )
            self.perform = gui.add_dropdown(
                "demo arm performs",
                [FOLLOW_PROMPTS, *[g.value for g in Gesture]],
                initial_value=FOLLOW_PROMPTS,
                order=order + 0.13,
                hint="demo mode: what the simulated gesture arm does",
            )
        self.source.on_update(self._on_source)
        self.train.on_click(self._on_train)
        self.cancel.on_click(self._on_cancel)
        self.use.on_click(self._on_use)
        self.perform.on_update(self._on_perform)
        self._thread = threading.Thread(target=self._run, name="semg-training", daemon=True)
        self._thread.start()

    # -- callbacks (viser's pool) ------------------------------------------------------------

    def _allowed(self, ev: Any, what: str) -> bool:
        if ev.client_id is None:
            return False  # a programmatic set, not an operator action
        if self.actions.lease.can_control(ev.client_id):
            return True
        msg = f"refused {what} from {self.actions.who(ev.client_id)}: view only"
        self._runner().log_event(msg)
        self._notify(ev, msg)
        return False

    def _notify(self, ev: Any, message: str) -> None:
        if ev.client is not None:
            ev.client.add_notification(
                title="Refused", body=message, auto_close_seconds=5.0, color="red"
            )

    def _on_source(self, ev: Any) -> None:
        if not self._allowed(ev, "gesture source"):
            return
        mode = GestureSourceMode(ev.target.value)
        with self._lock:
            self._mode = mode
        self._runner().post(SetGestureSource(mode, client=self.actions.who(ev.client_id)))

    def _on_perform(self, ev: Any) -> None:
        if not self._allowed(ev, "demo arm"):
            return
        with self._lock:
            self._perform = str(ev.target.value)

    def _on_train(self, ev: Any) -> None:
        if not self._allowed(ev, "gesture training"):
            return
        try:
            plan = TrainingPlan(
                classes=parse_classes(str(self.classes.value)),
                hold_s=float(self.hold.value),
                reps=int(self.reps.value),
                prepare_s=float(self.prepare.value),
            )
        except TrainingError as err:
            self._runner().log_event(f"gesture training refused: {err}")
            self._notify(ev, str(err))
            return
        runner = self._runner()
        source = find_classifier(runner)
        if source is None:
            msg = "gesture training: no gesture-arm EMG in this loop (no classifier source)"
            runner.log_event(msg)
            self._notify(ev, msg)
            return
        with self._lock:
            if self._session is not None:
                return
            source.start_capture()
            self._session = TrainingSession(plan, start_s=runner.now_s() + PANEL_PERIOD_S)
            self._session_source = source
            self._session_name = time.strftime("gestures-%Y%m%d-%H%M%S")
            self.result = None
        self.use.disabled = True
        self.result_view.content = result_html(None)
        self.train.visible, self.cancel.visible = False, True
        runner.log_event(
            f"gesture training by {self.actions.who(ev.client_id)}: {', '.join(plan.classes)}, "
            f"{plan.reps} x {plan.hold_s:g} s"
        )

    def _on_cancel(self, ev: Any) -> None:
        if not self._allowed(ev, "cancel training"):
            return
        self._end_session("training cancelled")

    def _on_use(self, ev: Any) -> None:
        if not self._allowed(ev, "use model"):
            return
        result = self.result
        runner = self._runner()
        source = find_classifier(runner)
        if result is None or source is None:
            self._notify(ev, "no trained model to use")
            return
        try:
            source.set_model(result.model)
        except ValueError as err:
            self._notify(ev, str(err))
            return
        with self._lock:
            self._active_model = result.model
            self._mode = GestureSourceMode.CLASSIFIER
        who = self.actions.who(ev.client_id)
        runner.post(SetGestureSource(GestureSourceMode.CLASSIFIER, client=who))
        runner.log_event(f"classifier model from {result.root.name} in use ({who})")

    # -- the panel thread ------------------------------------------------------------------

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(2.0)

    def _run(self) -> None:
        seen_running = False
        stopped_since: float | None = None
        while not self._stop.wait(PANEL_PERIOD_S):
            runner = self._runner()
            if runner.running:
                seen_running, stopped_since = True, None
            else:  # not started yet, being rebuilt, or the console stopped: touch nothing
                if seen_running:
                    stopped_since = stopped_since if stopped_since is not None else self._clock()
                    if self._clock() - stopped_since > STOPPED_EXIT_S:
                        return
                continue
            try:
                self._step(runner)
            except Exception:
                log.exception("training panel step failed")

    def _step(self, runner: LoopRunner) -> None:
        if runner is not self._last_runner:
            self._on_new_runner(runner)
        now = runner.now_s()
        with self._lock:
            session = self._session
        phase: Phase | None = None
        if session is not None and self._session_source is not None:
            session.add(self._session_source.drain_capture())
            phase = session.phase(now)
            self._show("prompt", prompt_html(phase))
            self._show("progress", round(100.0 * phase.progress, 1))
            if phase.kind == "done" and session.complete(now):
                self._finish(session, runner)
                phase = None
        self._apply_arm(runner, phase)
        source = find_classifier(runner)
        mode = runner.loop.gesture_mode
        self._show("status", classifier_html(source, mode))
        if mode is not self._seen_mode:  # follow the loop (not a pending operator choice)
            self._seen_mode = mode
            with self._lock:
                self._mode = mode  # the mode in use, kept across a reset (the config's at start)
            if self.source.value != mode.value:
                self.source.value = mode.value  # type: ignore[misc]

    def _show(self, key: str, value: Any) -> None:
        """Send a GUI update only when the value changed."""
        if self._shown.get(key) == value:
            return
        self._shown[key] = value
        if key == "prompt":
            self.prompt.content = value
        elif key == "progress":
            self.progress.value = value  # type: ignore[misc]
        elif key == "status":
            self.status.content = value

    def _finish(self, session: TrainingSession, runner: LoopRunner) -> None:
        if self._session_source is not None:
            self._session_source.stop_capture()
        with self._lock:
            self._session, self._session_source = None, None
            name = self._session_name
        self.train.visible, self.cancel.visible = True, False
        try:
            result = finish_session(session, sessions_dir=self.sessions_dir, name=name)
        except TrainingError as err:
            runner.log_event(f"gesture training failed: {err}")
            self.result_view.content = result_html(None, str(err))
            self._show("prompt", prompt_html(None, "training failed"))
            return
        self.result_view.content = result_html(result)
        self.use.disabled = False
        # published last: whoever sees a result sees the panel that shows it (a click on
        # "Use this model" in between is told there is no model yet)
        self.result = result
        self._show("prompt", prompt_html(None, "done: check the accuracy, then use this model"))
        runner.log_event(
            f"gestures trained: cross-validated accuracy {100 * result.cv.accuracy:.1f} % "
            f"({len(result.model.class_names)} classes), saved to {result.root}"
        )

    def _end_session(self, message: str) -> None:
        with self._lock:
            source, self._session_source = self._session_source, None
            had = self._session is not None
            self._session = None
        if source is not None:
            source.stop_capture()
        self.train.visible, self.cancel.visible = True, False
        if had:
            self._show("prompt", prompt_html(None, message))
            self._shown.pop("progress", None)
            self.progress.value = 0.0  # type: ignore[misc]
            self._runner().log_event(message)

    def _on_new_runner(self, runner: LoopRunner) -> None:
        """A rebuilt backend: end a session, re-install the model and the source in use."""
        first = self._last_runner is None
        self._last_runner = runner
        self._arm_applied = None
        if first:
            return
        self._end_session("training cancelled: the run was restarted")
        with self._lock:
            model, mode = self._active_model, self._mode
        source = find_classifier(runner)
        if model is not None and source is not None:
            try:
                source.set_model(model)
            except ValueError as err:
                runner.log_event(f"classifier model not re-installed: {err}")
        if mode is not runner.loop.gesture_mode:
            runner.post(SetGestureSource(mode, client="kept across the reset"))

    def _apply_arm(self, runner: LoopRunner, phase: Phase | None) -> None:
        """Demo mode: make the simulated gesture arm perform what the dropdown says."""
        rig = runner.rig
        set_arm = getattr(rig, "set_gesture_arm", None)
        if set_arm is None:
            return
        with self._lock:
            perform = self._perform
        if perform != FOLLOW_PROMPTS:
            gesture = Gesture(perform)
        elif phase is not None and phase.kind == "hold" and phase.step is not None:
            known = {g.value for g in Gesture}
            name = phase.step.class_name
            gesture = Gesture(name) if name in known else Gesture.REST
        else:
            gesture = Gesture.REST
        key = (id(runner), gesture)
        if self._arm_applied == key:
            return
        self._arm_applied = key
        runner.call_in_loop(lambda _t: set_arm(gesture))


def add_panel(
    server: viser.ViserServer,
    *,
    actions: ConsoleActions,
    runner: Callable[[], LoopRunner],
    order: float = 33.0,
    sessions_dir: Path | None = None,
) -> TrainingPanel:
    """The page's hook: the "Gestures" folder (source selector, training flow, demo arm)."""
    return TrainingPanel(
        server, actions=actions, runner=runner, order=order, sessions_dir=sessions_dir
    )
