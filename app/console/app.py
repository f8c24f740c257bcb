"""`ConsoleApp`: the simulated rig, the control loop and its thread, the viser page, composed.

Start-up order: the backend (rig -> loop -> runner) is built first, then the viser server and
the page, then the loop thread and the UI thread start. `stop()` reverses it and leaves the robot
commanded to zero speed.

"Reset robot" and "pick a scenario" rebuild the backend (a new rig, loop and runner, their clocks
from 0): the simulated world and the loop stay on one time axis, and nothing from the old run (map,
command, reference, placed boxes) leaks into the new one. A reset keeps the planner and stiffness
settings in use; a new scenario starts from the configuration plus its own planner overrides. A
latched E-STOP stays latched across both.

Real devices (`ConsoleOptions.devices`, see app.devices.DeviceSelection): the drivers are built
and opened with the backend (a failure is one line naming the device and its port), stamp their
samples with the runner's loop clock (a `LateClock` bound once the runner exists, so source ages
are measured on the loop's time axis and a silent device goes stale), and are closed after the
runner stopped (the loop has commanded zero speed; the RoboClaw driver sends zeros again on
close). Simulated roles still come from the simulated rig. With a real lidar and base the
runner gets no rig (there is no true pose or world outline to draw) and the page's box / stall
tools refuse. A reset or a new scenario closes the drivers and opens fresh ones: a new runner
starts its clock at 0, and samples stamped on the old time axis would otherwise look fresh.

Recording (`ConsoleOptions.record_dir`, `semg console --record DIR`): a session file starts with
the console and at every reset / scenario change (each file replays from a fresh loop); the
page's Record button stops and starts it (app.console.session_panel).

Replay (`ConsoleOptions.replay`, `semg console --replay FILE.mcap`): no rig and no devices; a
`ReplayRunner` plays the recording through a fresh loop on the page, with play / pause / speed /
seek. A seek swaps in a new replay runner, which the page redraws from like after a restart.

ROS 2 (`--lidar ros2 --base ros2`): the console's state goes out on the robot's domain for
RViz2 / Foxglove (hardware.ros2.publisher) from the page's refresh thread, once per frame drawn,
never from the loop's thread; the health rows say what a ROS 2 source refused and why. On stop
the loop commands zero, then the base publishes zero once more and the participant leaves.

EMG from other amplifiers (`--emg lsl | cyton:PORT`, `--gestures lsl`): the recording's session
says the stream's rate, units and labels (`devices.emg_stream`), so a replay feeds the same
stream to a fresh loop. `--gesture-model FILE` installs a trained model on the loop's classifier
at every (re)build and starts the loop listening to it; `--lsl-out` publishes every tick's
state and markers on LSL (app.lsl_out) from the loop's thread, across resets.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import cast

import numpy as np
import viser

from app.config import Config
from app.console import draw
from app.console.actions import ConsoleActions
from app.console.lease import ControlLease, LeaseParams
from app.console.page import ConsolePage, DemoOptions, PageParams
from app.console.replay_runner import ReplayRunner, clamp_seek
from app.console.runner import LoopRunner, RunnerParams, Snapshot
from app.console.security import AccessControl, client_url
from app.console.session_panel import RecordControls, ReplayControls
from app.devices import (
    DeviceSelection,
    LateClock,
    RealDevices,
    build_devices,
    health_details,
    open_devices,
)
from app.errors import UserError
from app.gesture_models import load_model
from app.loop import ControlLoop, EStopAction, TickRecord
from app.lsl_out import ConsoleLslOutlets
from app.recording.codec import emg_stream_to_dict
from app.recording.reader import Recording
from app.recording.writer import SessionRecorder
from app.run import scenario_config
from app.scenario import Scenario, builtin_scenarios, load_scenario
from app.simrig import SimRig, build_sim_rig
from core.command import GestureSourceMode
from core.gestures import LdaModel
from hardware.classifier_source import ClassifierGestureSource
from hardware.interfaces import EmgSource
from hardware.ros2.publisher import CostmapArrays
from hardware.stream_info import emg_stream_info

log = logging.getLogger(__name__)

LOCALHOST = "127.0.0.1"
VIEWPORT_ASPECT = 1.6  # a typical browser window, for the initial camera
PANEL_FRACTION = 0.3  # of the width, covered by viser's control panel


@dataclass(frozen=True, slots=True)
class ConsoleOptions:
    host: str = LOCALHOST
    port: int = 8080
    scenario: str = "room"  # a built-in name or a path to a scenario TOML
    autoplay: bool = False
    seed: int = 0
    initial_effort: float = 0.3  # demo arm effort until the slider moves
    ui_rate_hz: float = 15.0
    environment_map: bool = False
    handover_timeout_s: float = 10.0
    token: str | None = None  # clients must present ?token= to drive (security.py)
    devices: DeviceSelection = field(default_factory=DeviceSelection)  # all sim = demo mode
    record_dir: str | None = None  # record every session into this folder
    replay: str | None = None  # play this recording instead of running a rig
    lsl_out: bool = False  # the console's markers and state as LSL streams (app.lsl_out)
    gesture_model: str | None = None  # a model file for the classifier (semg gestures train)

    def __post_init__(self) -> None:
        if not self.host.strip():
            raise ValueError("host: expected an address, got an empty string")
        if isinstance(self.port, bool) or not (0 <= self.port <= 65535):
            raise ValueError(f"port: expected 0 .. 65535, got {self.port!r}")
        if not (math.isfinite(self.initial_effort) and 0.0 <= self.initial_effort <= 1.0):
            raise ValueError(f"initial_effort: expected 0 .. 1, got {self.initial_effort}")
        PageParams(ui_rate_hz=self.ui_rate_hz)
        LeaseParams(handover_timeout_s=self.handover_timeout_s)


@dataclass(frozen=True, slots=True)
class Backend:
    """One run: the scenario, its rig, the loop on the rig's devices and the loop's thread."""

    label: str  # how the scenario was asked for (name or path)
    scenario: Scenario
    config: Config
    rig: SimRig
    loop: ControlLoop
    runner: LoopRunner
    devices: RealDevices = field(default_factory=RealDevices)  # open drivers; empty in demo

    @property
    def world_simulated(self) -> bool:
        return self.devices.lidar is None and self.devices.base is None


class _RealWorldRig:
    """What the page's rig tools reach when the lidar and base are real: the simulated EMG arm's
    effort still works; boxes and stalls belong to the simulator and are refused."""

    def __init__(self, rig: SimRig) -> None:
        self._rig = rig

    def set_effort(self, effort: float) -> None:
        self._rig.set_effort(effort)

    def add_box(self, center_xy_m: tuple[float, float], size_m: float, t_s: float) -> None:
        raise ValueError("boxes need the simulated lidar and base")

    def stall(self, source: str, stalled: bool) -> None:
        raise ValueError("stalls are injected into simulated devices only")


def build_backend(
    label: str,
    scenario: Scenario,
    config: Config,
    *,
    options: ConsoleOptions,
    effort: float,
    devices: RealDevices | None = None,
    model: LdaModel | None = None,
) -> Backend:
    """rig -> (real drivers, opened) -> loop -> runner; `devices` given = already open drivers
    (their clock is a LateClock, rebound here); `model`: installed on the loop's classifier.
    Raises UserError if a driver cannot open, the EMG stream does not fit the config or the
    model; the drivers opened are closed again."""
    rig = build_sim_rig(scenario, seed=options.seed, config=config, autoplay=options.autoplay)
    if not options.autoplay:
        rig.set_effort(effort)
    clock = LateClock()
    if devices is None:
        devices = RealDevices()
        if not options.devices.all_simulated:
            devices = build_devices(
                options.devices.specs(),
                hardware=config.hardware,
                geometry=config.robot,
                clock=clock,
                gestures=config.gestures,
            )
            open_devices(devices)
    sources = rig.loop_sources()
    if devices.emg is not None:
        sources["emg"] = devices.emg
    if devices.gestures is not None:
        sources["gestures"] = [devices.gestures, *_real_arm_classifier(devices, config)] + [
            g for g in sources["gestures"] if not isinstance(g, ClassifierGestureSource)
        ]
    if devices.lidar is not None:
        sources["scans"] = devices.lidar
    if devices.base is not None:
        sources["base"] = devices.base
    try:
        loop = ControlLoop(config, **sources)
        if model is not None:
            _install_model(loop, model)
        world_sim = devices.lidar is None and devices.base is None
        runner = LoopRunner(
            loop, rig=rig if world_sim else None, params=RunnerParams(period_s=config.loop.period_s)
        )
    except BaseException:
        devices.close()
        raise
    clock.bind(runner.now_s)
    return Backend(label, scenario, config, rig, loop, runner, devices)


def _install_model(loop: ControlLoop, model: LdaModel) -> None:
    """`--gesture-model`: the model on the loop's classifier (UserError if none, or if the
    model does not fit its stream: rate, units, channels)."""
    classifier = next(
        (s for s in loop.gesture_sources if isinstance(s, ClassifierGestureSource)), None
    )
    if classifier is None:
        raise UserError("--gesture-model: this loop has no classifier (no gesture-arm EMG)")
    try:
        classifier.set_model(model)
    except ValueError as err:
        raise UserError(f"--gesture-model: {err}") from None


def _real_arm_classifier(devices: RealDevices, config: Config) -> list[ClassifierGestureSource]:
    """The trainable classifier on the real gesture armband's raw EMG (it replaces the simulated
    arm's). None when one armband serves both arms: its EMG stream feeds the stiffness stage,
    and two readers of one stream would each see only part of it."""
    arm = devices.gestures
    if arm is None or arm is devices.emg or not hasattr(arm, "read_emg"):
        return []
    return [
        ClassifierGestureSource(
            cast(EmgSource, arm),
            name=f"classifier ({getattr(arm, 'name', 'gesture arm')})",
            post=config.gestures.post(),
            command_map=config.gestures.command_map(),
        )
    ]


class ConsoleApp:
    """The console in demo mode. `start()` serves the page; `url` says where."""

    def __init__(self, config: Config, options: ConsoleOptions | None = None) -> None:
        self.config = config
        self.options = options if options is not None else ConsoleOptions()
        self.access = AccessControl(self.options.token)
        self.lease = ControlLease(
            LeaseParams(self.options.handover_timeout_s), may_control=self.access.may_control
        )
        self._restart_lock = threading.Lock()
        self._backend: Backend | None = None
        self._replay: ReplayRunner | None = None
        self.recording: Recording | None = None
        self.record_controls: RecordControls | None = None
        self.replay_controls: ReplayControls | None = None
        self.server: viser.ViserServer | None = None
        self.page: ConsolePage | None = None
        self.lsl_out: ConsoleLslOutlets | None = None
        self._model: LdaModel | None = None
        self.actions = ConsoleActions(
            lease=self.lease,
            runner=lambda: self.runner,
            rig=self._demo_rig,
            load_scenario=self.restart,
        )

    # -- state --------------------------------------------------------------------------------

    @property
    def backend(self) -> Backend:
        if self._backend is None:
            raise RuntimeError("ConsoleApp: not started")
        return self._backend

    def _demo_rig(self) -> SimRig | _RealWorldRig | None:
        if self._replay is not None:
            return None  # a replay has no world to change
        backend = self.backend
        return backend.rig if backend.world_simulated else _RealWorldRig(backend.rig)

    @property
    def runner(self) -> LoopRunner:
        if self._replay is not None:
            return self._replay
        return self.backend.runner

    @property
    def replay_runner(self) -> ReplayRunner:
        if self._replay is None:
            raise RuntimeError("ConsoleApp: not replaying")
        return self._replay

    @property
    def rig(self) -> SimRig:
        return self.backend.rig

    def latest(self) -> Snapshot | None:
        return self.runner.latest()

    @property
    def url(self) -> str:
        if self.server is None:
            raise RuntimeError("ConsoleApp: not started")
        return client_url(self.options.host, self.server.get_port(), self.options.token)

    # -- life cycle ---------------------------------------------------------------------------

    def start(self) -> None:
        """Build and start everything; UserError for a bad scenario, recording or folder."""
        if self.options.replay is not None:
            self._start_replay(self.options.replay)
            return
        label = self.options.scenario
        scenario = load_scenario(label)
        if self.options.gesture_model is not None:
            self._model = load_model(Path(self.options.gesture_model))
            loop_params = replace(self.config.loop, gesture_source=GestureSourceMode.CLASSIFIER)
            self.config = replace(self.config, loop=loop_params)
        config = scenario_config(self.config, scenario, planner=None, variant=None)
        recorder = None
        if self.options.record_dir is not None:
            recorder = _session_recorder(self.options.record_dir)
        self._backend = build_backend(
            label,
            scenario,
            config,
            options=self.options,
            effort=self.options.initial_effort,
            model=self._model,
        )
        try:
            if self.options.lsl_out:
                self.lsl_out = _open_lsl_out(lambda: self.backend.runner.now_s())
            server = self._serve()
        except UserError:
            self._backend.devices.close()
            self._close_lsl_out()
            raise
        self._backend.runner.tick_hook = self._tick_hook()
        self.server = server

        # registered before the page's own callback, so the lease knows the client's rights
        def admit(client: viser.ClientHandle) -> None:
            self.access.admit_connection(client.client_id, server)

        server.on_client_connect(admit)
        server.on_client_disconnect(lambda c: self.access.forget(c.client_id))
        self.page = ConsolePage(
            server,
            actions=self.actions,
            runner=lambda: self.backend.runner,
            geometry=self.config.robot,
            params=self._page_params(scenario),
            demo=DemoOptions(
                scenarios=tuple(builtin_scenarios()), current=lambda: self.backend.label
            ),
            health_details=lambda: health_details(self.backend.devices),
            on_frame=self._publish_state,
        )
        if recorder is not None:
            self.record_controls = RecordControls(
                server.gui,
                recorder=recorder,
                lease=self.lease,
                runner=lambda: self.backend.runner,
                session=self._session,
            )
            self.record_controls.start("console start")
        self._backend.runner.start()
        self.page.start()

    def _serve(self) -> viser.ViserServer:
        try:
            return viser.ViserServer(
                host=self.options.host, port=self.options.port, label="semg console", verbose=False
            )
        except OSError as err:
            raise UserError(
                f"cannot serve on {self.options.host}:{self.options.port}: {err.strerror}"
            ) from None

    def _tick_hook(self) -> Callable[[TickRecord], None] | None:
        return None if self.lsl_out is None else self.lsl_out.push

    def _close_lsl_out(self) -> None:
        if self.lsl_out is not None:
            self.lsl_out.close()
            self.lsl_out = None

    def _publish_state(self, snap: Snapshot) -> None:
        """The console's state on the ROS 2 domain (page thread; skipped during a rebuild)."""
        if not self._restart_lock.acquire(blocking=False):
            return
        try:
            backend = self._backend
            ros2 = None if backend is None else backend.devices.ros2
            state = None if ros2 is None else ros2.state
            if backend is None or state is None or snap is not backend.runner.latest():
                return
            rec = snap.record
            costmap = None
            if snap.costmap is not None and state.wants_costmap(rec.t_s):
                c = snap.costmap
                costmap = CostmapArrays(c.costs, c.origin_xy_m, c.resolution_m)
            state.publish(
                rec,
                safe_distance_m=snap.planner_params.safe_distance_m,
                costmap=costmap,
                details=health_details(backend.devices),
            )
        finally:
            self._restart_lock.release()

    def _session(self) -> dict[str, object]:
        """What a recording's session message says about the current backend: the device
        specs and the EMG stream (rate, units, labels) the loop reads."""
        b = self.backend
        specs: dict[str, object] = {
            role.value: str(spec) for role, spec in self.options.devices.specs().items()
        }
        specs["emg_stream"] = emg_stream_to_dict(emg_stream_info(b.loop.emg))
        return {
            "config": b.config,
            "scenario": b.scenario,
            "seed": self.options.seed,
            "devices": specs,
        }

    def _start_replay(self, path: str) -> None:
        recording = Recording.open(path)
        if not recording.records:
            raise UserError(f"{path}: the recording holds no complete tick")
        self.recording = recording
        self._replay = ReplayRunner(recording)
        server = self._serve()
        self.server = server
        points = [np.array([[r.pose.x_m, r.pose.y_m] for r in recording.records])]
        points += [np.asarray(p) for p in recording.obstacles_at(0.0)]
        self.page = ConsolePage(
            server,
            actions=self.actions,
            runner=lambda: self.runner,
            geometry=recording.config.robot,
            params=self._page_params_for(np.concatenate(points)),
            demo=None,
        )
        self.replay_controls = ReplayControls(
            server.gui, runner=lambda: self.replay_runner, seek=self.seek
        )
        self._replay.start()
        self.page.start()
        self.replay_controls.start()

    def seek(self, t_s: float) -> None:
        """Replay from t_s: a new replay runner, fast-forwarded silently, same speed and play."""
        with self._restart_lock:
            old = self.replay_runner
            state = old.state()
            new = ReplayRunner(
                old.recording,
                start_s=clamp_seek(old.recording, t_s),
                speed=state.speed,
                playing=state.playing,
            )
            old.stop()
            self._replay = new
            new.log_event(f"seek to {new.position_s:.2f} s")
            new.start()

    def _page_params(self, scenario: Scenario) -> PageParams:
        """The page's settings, with the initial camera over the scenario's obstacles."""
        points = [np.asarray(scenario.robot.start_xy_m, dtype=np.float64).reshape(1, 2)]
        points += [np.asarray(o.polygon_at(0.0)) for o in scenario.obstacles]
        return self._page_params_for(np.concatenate(points))

    def _page_params_for(self, points_xy_m: np.ndarray) -> PageParams:
        """The page's settings, with the initial camera over these points."""
        base = PageParams(
            ui_rate_hz=self.options.ui_rate_hz, environment_map=self.options.environment_map
        )
        center, height = draw.top_down_view(
            points_xy_m,
            fov_rad=math.radians(base.camera_fov_deg),
            aspect=VIEWPORT_ASPECT,
            panel_fraction=PANEL_FRACTION,
        )
        return replace(base, view_center_xy_m=center, camera_height_m=min(height, 100.0))

    def restart(self, label: str | None, who: str) -> None:
        """Rebuild the backend: `label` None resets the robot in the current scenario."""
        if self._replay is not None:
            self._replay.log_event(f"replay: reset / scenario change by {who} not available")
            return
        with self._restart_lock:
            old = self.backend
            snap = old.runner.latest()
            if label is None or label == old.label:
                label, scenario = old.label, old.scenario
                config = old.config
                if snap is not None:
                    config = replace(
                        config, planner=snap.planner_params, stiffness=snap.stiffness_params
                    )
                what = f"robot reset by {who}"
            else:
                try:
                    if label not in builtin_scenarios():  # a page sends names, never paths
                        raise UserError("expected a built-in scenario name")
                    scenario = load_scenario(label)
                except UserError as err:
                    old.runner.log_event(f"scenario {label!r} refused: {err}")
                    return
                config = scenario_config(self.config, scenario, planner=None, variant=None)
                what = f"scenario {scenario.name} by {who}"
            estopped = snap is not None and snap.record.estopped
            effort = old.rig.emg.effort
            old.runner.stop()
            old.devices.close()
            try:
                new = build_backend(
                    label, scenario, config, options=self.options, effort=effort, model=self._model
                )
            except UserError as err:
                # The drivers did not come back: keep the old (stopped) backend on the page.
                old.runner.log_event(f"{what} failed: {err}; the robot stays stopped")
                return
            if estopped:
                new.runner.post(EStopAction(client="E-STOP kept across the reset"))
            new.runner.log_event(what)
            new.runner.tick_hook = self._tick_hook()
            self._backend = new
            if self.record_controls is not None:
                self.record_controls.on_new_runner(old.runner, new.runner)
            new.runner.start()

    def stop(self) -> None:
        """Stop the UI, then the loop (zero speed), the recording, then the server."""
        if self.page is not None:
            self.page.stop()
        if self.replay_controls is not None:
            self.replay_controls.close()
        if self._replay is not None:
            self._replay.stop()
        if self._backend is not None:
            self._backend.runner.stop()
            self._backend.runner.tick_hook = None
            self._backend.devices.close()
        self._close_lsl_out()
        if self.record_controls is not None:
            self.record_controls.close()
        if self.server is not None:
            self.server.stop()


def _open_lsl_out(loop_clock: Callable[[], float]) -> ConsoleLslOutlets:
    """`--lsl-out`: the marker and state outlets, open (UserError if liblsl refuses)."""
    outlets = ConsoleLslOutlets(loop_clock=loop_clock)
    try:
        outlets.open()
    except (RuntimeError, OSError, ValueError) as err:
        raise UserError(f"--lsl-out: cannot create the LSL outlets: {err}") from None
    return outlets


def _session_recorder(directory: str) -> SessionRecorder:
    """A SessionRecorder on `directory`, refused at start (one line) if it cannot hold files."""
    path = Path(directory)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".semg-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise UserError(f"{path}: cannot record here: {err.strerror or err}") from None
    return SessionRecorder(path)
