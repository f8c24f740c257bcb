"""Side-panel text for the console: pure functions from a tick record to HTML (no viser here).

Every block carries an element id and data-* attributes with the raw values, so the browser
tests read the page the operator sees rather than scraping the styled text.
"""

from __future__ import annotations

import enum
import html
import math
from collections.abc import Mapping, Sequence

from app.loop import SourceHealth, TickRecord
from core.command import Command
from core.escape import SideChoice
from core.ntbug import NTBugParams, Pattern
from core.types import Gesture, GestureOrigin

PATTERN_COLOUR: dict[Pattern, str] = {
    Pattern.COMPLIANT: "#2f9e44",  # green: the robot does what the operator says
    Pattern.FOLLOW_OUTLINE: "#e8590c",  # orange: going round an obstacle
    Pattern.TOWARD_LINE: "#1c7ed6",  # blue: heading back to the command line
    Pattern.ALONG_COMMAND: "#ae3ec9",  # purple: along the command near an obstacle
}
STALE_COLOUR = "#e03131"
FRESH_COLOUR = "#2f9e44"

HEALTH_ROLES: tuple[str, ...] = ("EMG", "lidar", "base")
"""The roles of `TickRecord.health`, in the loop's order."""

PLANNER_LABEL = {"ntbug1": "NT-Bug1", "ntbug2": "NT-Bug2"}


class Mode(enum.Enum):
    COMPLIANT = "compliant"
    AVOIDING = "avoiding"


def mode_of(pattern: Pattern) -> Mode:
    """Compliant in pattern 0, avoiding in the other patterns."""
    return Mode.COMPLIANT if pattern is Pattern.COMPLIANT else Mode.AVOIDING


def stiffness_percent(rho: float) -> float:
    """rho in [0, 1] as the bar's 0..100 (clipped; nan -> 0)."""
    if not math.isfinite(rho):
        return 0.0
    return min(100.0, max(0.0, 100.0 * rho))


def escape_text(params: NTBugParams, escape: SideChoice | None) -> str:
    """The escape side setting and, during an encounter, the side in use and why."""
    text = f"escape {params.escape_side.value}"
    if escape is not None:
        text += f": {escape.describe()}"
    return text


def pattern_html(pattern: Pattern, params: NTBugParams, escape: SideChoice | None = None) -> str:
    colour = PATTERN_COLOUR[pattern]
    mode = mode_of(pattern)
    planner = PLANNER_LABEL.get(params.planner.value, params.planner.value)
    side = html.escape(escape_text(params, escape))
    side_data = "" if escape is None else escape.side.value
    reason = "" if escape is None else escape.reason.value
    return (
        f'<div id="semg-pattern" data-pattern="{int(pattern)}" data-mode="{mode.value}" '
        f'style="background:{colour};color:#fff;font-size:1.5em;font-weight:700;'
        f'padding:10px 8px;border-radius:8px;text-align:center">{html.escape(pattern.label)}</div>'
        f'<div id="semg-planner" data-planner="{params.planner.value}" '
        f'data-variant="{params.variant.value}" style="margin-top:4px;font-size:0.95em">'
        f"{planner} ({params.variant.value}), l_safe {params.safe_distance_m:.2f} m "
        f"&middot; mode <b>{mode.value}</b></div>"
        f'<div id="semg-escape" data-side="{side_data}" data-reason="{reason}" '
        f'style="font-size:0.9em">{side}</div>'
    )


def _fmt(value: float, spec: str, unit: str = "") -> str:
    return f"{value:{spec}}{unit}" if math.isfinite(value) else "&ndash;"


def stiffness_html(record: TickRecord) -> str:
    pct = stiffness_percent(record.rho)
    return (
        f'<div id="semg-stiffness" data-rho="{record.rho:.6g}" data-zeta="{record.zeta:.6g}" '
        f'data-v="{record.v_linear_mps:.6g}">stiffness rho <b>{pct:.0f} %</b> &middot; '
        f"zeta {_fmt(record.zeta, '.1f')} &middot; v_linear "
        f"{_fmt(record.v_linear_mps, '.3f', ' m/s')}</div>"
    )


GESTURE_WORD: dict[Gesture, str] = {
    Gesture.REST: "rest",
    Gesture.FIST: "fist",
    Gesture.FINGERS_SPREAD: "fingers spread",
    Gesture.WAVE_IN: "wave in",
    Gesture.WAVE_OUT: "wave out",
    Gesture.DOUBLE_TAP: "double tap",
}


def gesture_html(gesture: Gesture | None, origin: GestureOrigin | None) -> str:
    if gesture is None:
        return '<div id="semg-gesture" data-gesture="" data-origin="">gesture: none yet</div>'
    where = origin.value if origin is not None else "?"
    return (
        f'<div id="semg-gesture" data-gesture="{gesture.value}" data-origin="{html.escape(where)}">'
        f"gesture <b>{GESTURE_WORD[gesture]}</b> from {html.escape(where)}</div>"
    )


def robot_html(record: TickRecord) -> str:
    p = record.pose
    moving = record.command is not Command.STOP
    reasons = record.stop_reasons
    reason_text = (
        "" if not reasons else " &middot; held: " + html.escape(str(reasons.name or reasons))
    )
    estop = ' &middot; <b style="color:#e03131">E-STOP latched</b>' if record.estopped else ""
    return (
        f'<div id="semg-robot" data-x="{p.x_m:.6f}" data-y="{p.y_m:.6f}" '
        f'data-heading="{p.heading_rad:.6f}" data-command="{record.command.value}" '
        f'data-estop="{int(record.estopped)}" data-moving="{int(moving)}" '
        f'data-vx="{record.twist_applied.vx_mps:.6f}" data-vy="{record.twist_applied.vy_mps:.6f}" '
        f'data-l="{record.closest_obstacle_m:.6g}" data-tick="{record.tick}">'
        f"x {p.x_m:+.2f} m, y {p.y_m:+.2f} m &middot; command <b>{record.command.value}</b>"
        f" &middot; l {_fmt(record.closest_obstacle_m, '.2f', ' m')}{reason_text}{estop}</div>"
    )


def source_kind(device_name: str) -> str:
    """'sim' for the simulated twins (named sim-*), 'device' otherwise."""
    return "sim" if device_name.startswith("sim") else "device"


def _kind_text(device_name: str) -> str:
    """'sim', or a real device's name, which says its driver and port (rplidar:/dev/ttyUSB0)."""
    return "sim" if source_kind(device_name) == "sim" else device_name


def _age_text(age_s: float) -> str:
    if not math.isfinite(age_s):
        return "no sample yet"
    return f"{age_s * 1e3:.0f} ms" if age_s < 10.0 else f"{age_s:.0f} s"


def health_html(health: Sequence[SourceHealth], details: Mapping[str, str] | None = None) -> str:
    """The source table; details: device name -> a line under its row (why a ROS 2 source
    refused messages, an LSL stream's lost samples), also in the row's data-detail."""
    rows = []
    for role, h in zip(HEALTH_ROLES, health, strict=False):
        colour = STALE_COLOUR if h.stale else FRESH_COLOUR
        state = "STALE" if h.stale else "ok"
        weight = 700 if h.stale else 400
        detail = (details or {}).get(h.name, "")
        rows.append(
            f'<tr id="semg-health-{role.lower()}" data-stale="{int(h.stale)}" '
            f'data-age="{h.age_s:.6g}" style="color:{colour};font-weight:{weight}" '
            f'data-name="{html.escape(h.name)}" data-detail="{html.escape(detail)}">'
            f"<td>{role}</td><td>{html.escape(_kind_text(h.name))}</td>"
            f"<td>{_age_text(h.age_s)}</td>"
            f"<td>{state}</td></tr>"
        )
        if detail:
            rows.append(
                f'<tr id="semg-health-{role.lower()}-detail" style="color:#495057;'
                f'font-size:0.85em"><td></td><td colspan="3">{html.escape(detail)}</td></tr>'
            )
    return (
        '<table id="semg-health" style="width:100%;font-size:0.9em">'
        "<tr><th align=left>source</th><th align=left>kind</th><th align=left>age</th>"
        f"<th align=left>state</th></tr>{''.join(rows)}</table>"
    )


def lease_html(*, client_id: int, holder: int | None, pending_from: int | None) -> str:
    """The per-client banner: who drives, and a pending request."""
    if holder == client_id:
        text, colour, role = "You have control", "#2f9e44", "holder"
    elif holder is None:
        text, colour, role = "Nobody has control: take it to drive", "#868e96", "viewer"
    else:
        text, colour, role = f"View only: client {holder} has control", "#868e96", "viewer"
    ask = ""
    if pending_from is not None and holder == client_id:
        ask = f"<div><b>Client {pending_from} asks for control.</b></div>"
    elif pending_from == client_id:
        ask = "<div>Request sent; waiting for the holder.</div>"
    return (
        f'<div id="semg-lease" data-role="{role}" data-client="{client_id}" '
        f'data-holder="{"" if holder is None else holder}" '
        f'style="border-left:6px solid {colour};padding:4px 8px"><b>{text}</b> '
        f"(you are client {client_id}){ask}</div>"
    )


def events_html(lines: Sequence[str]) -> str:
    body = "<br>".join(html.escape(s) for s in lines)
    return f'<div id="semg-events" style="font-size:0.8em;font-family:monospace">{body}</div>'
