"""The monitor's full-screen terminal view, drawn with ``rich``.

``rich`` (a well-kept library) lays out panels, tables and bars, redraws only
what changed and restores the terminal on exit, which a hand-written curses
loop would have to get right itself. :func:`render` is a pure function of the
state, so tests can draw a screen into a string without a terminal.
"""

from __future__ import annotations

import io
import math
import time
from collections.abc import Callable

from rich.console import Console, RenderableType
from rich.layout import Layout
from rich.live import Live
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from robot_app.monitor_state import MonitorState, clock

_STATE_STYLE = {"ok": "green", "degraded": "yellow", "deaf": "bold red", "dead": "bold red"}
_STATUS_STYLE = {"[o]": "", "[*]": "bold yellow", "[✓]": "green", "[x]": "red"}


def _tree(state: MonitorState, height: int) -> RenderableType:
    snap = state.tree
    if snap is None:
        return Panel(
            Text("no snapshot yet (the tree publishes one every few ticks while watched)"),
            title="Tree",
        )
    lines = snap.ascii.rstrip("\n").splitlines()
    if len(lines) > height - 2:
        # Too tall: keep the nodes that were ticked (not INVALID, shown "[-]" by py_trees).
        lines = [ln for ln in lines if not ln.rstrip().endswith("[-]")] or lines
    text = Text(no_wrap=True, overflow="ellipsis")
    for ln in lines[: max(1, height - 2)]:
        style = ""
        if ln.rstrip().endswith(("[*]", "[RUNNING]")):
            style = "bold yellow"
        elif ln.rstrip().endswith(("[✓]", "[o]", "[SUCCESS]")):
            style = "green"
        elif ln.rstrip().endswith(("[✕]", "[x]", "[FAILURE]")):
            style = "red"
        text.append(ln + "\n", style=style)
    return Panel(text, title=f"Tree · tick {snap.tick} · {clock(snap.t)}", title_align="left")


def _posterior(state: MonitorState) -> RenderableType:
    post = state.posterior
    table = Table(expand=True, box=None, pad_edge=False)
    table.add_column("room", no_wrap=True)
    table.add_column("P(room | sound)", ratio=1, no_wrap=True, overflow="crop")
    table.add_column("", no_wrap=True)
    if post is None:
        return Panel(Text("no posterior yet"), title="Where the sound came from")
    for room, p in sorted(post.rooms.items(), key=lambda kv: -kv[1]):
        bar = "█" * int(round(p * 20))
        note = []
        if room == post.best:
            note.append("[bold cyan]next to search[/]")
        if room in post.checked:
            note.append("checked")
        if room in post.unreachable:
            note.append("[red]unreachable[/]")
        table.add_row(room, f"{p:4.2f} [cyan]{bar}[/]", " ".join(note))
    return Panel(table, title=f"Where the sound came from · {clock(post.t)}", title_align="left")


def _health(state: MonitorState) -> RenderableType:
    table = Table(expand=True, box=None, pad_edge=False)
    for col in ("component", "alive", "health", "note"):
        table.add_column(col)
    for c in sorted(state.components.values(), key=lambda c: c.name):
        alive = {True: "[green]up[/]", False: "[bold red]DOWN[/]", None: "-"}[c.alive]
        health = f"[{_STATE_STYLE.get(c.state, '')}]{c.state}[/]" if c.state else "-"
        table.add_row(c.name, alive, health, c.message)
    if not state.components:
        return Panel(Text("no component seen yet"), title="Health")
    return Panel(table, title="Health", title_align="left")


def _alerts(state: MonitorState) -> RenderableType:
    if not state.alerts:
        return Panel(Text("none", style="green"), title="Alerts", title_align="left")
    table = Table(expand=True, box=None, pad_edge=False)
    table.add_column("time", no_wrap=True)
    table.add_column("class", no_wrap=True)
    table.add_column("room", no_wrap=True)
    table.add_column("conf", no_wrap=True)
    table.add_column("state", no_wrap=True, min_width=6)  # ACTIVE must stay readable
    table.add_column("image", overflow="ellipsis", ratio=1)
    for v in state.alerts.values():
        a = v.alert
        style = "green" if v.acked_at else ("bold magenta" if v.unverified else "bold red")
        image = v.image_path or ("yes" if a.image_jpeg_b64 else "-")
        table.add_row(
            clock(a.t)[:8],
            a.emergency_class,
            a.room,
            f"{a.confidence:.2f}",
            f"[{style}]{'UNVERIFIED' if v.unverified and not v.acked_at else v.state}[/]",
            image,
        )
    return Panel(table, title="Alerts", title_align="left", border_style="red")


def _timeline(state: MonitorState, height: int) -> RenderableType:
    entries = state.timeline[-max(1, height - 2) :]
    text = Text(no_wrap=True, overflow="ellipsis")
    for e in entries:
        style = {
            "ALERT": "bold red",
            "UNVERIFIED": "bold magenta",
            "OUTCOME": "bold",
            "heard": "yellow",
        }.get(e.kind, "")
        text.append(e.line() + "\n", style=style)
    return Panel(text or Text("nothing yet"), title="Timeline", title_align="left")


def render(state: MonitorState, width: int = 120, height: int = 40, header: str = "") -> Layout:
    """The whole screen for ``state`` at this size."""
    pose = state.pose
    where = (
        f"pose ({pose.x:.2f}, {pose.y:.2f}) {math.degrees(pose.yaw):.0f}°, step {pose.step}"
        if pose is not None
        else "no pose yet"
    )
    outcome = f" · {state.outcomes[-1].outcome.upper()}" if state.outcomes else ""
    top = Text(
        f" HomeEmergency monitor · robot {state.robot_id!r} on {state.endpoint} · "
        f"{time.strftime('%H:%M:%S')} · {where}{outcome}{' · ' + header if header else ''}",
        style="bold white on blue",
        no_wrap=True,
        overflow="ellipsis",
    )
    layout = Layout()
    timeline_h = max(6, height // 3)
    body_h = height - 1 - timeline_h
    layout.split_column(
        Layout(top, size=1),
        Layout(name="body", size=body_h),
        Layout(_timeline(state, timeline_h), name="timeline"),
    )
    layout["body"].split_row(
        Layout(_tree(state, body_h), name="tree", ratio=1),
        Layout(name="side", ratio=1),
    )
    layout["body"]["side"].split_column(
        Layout(_alerts(state), size=min(8, 3 + len(state.alerts))),
        Layout(_posterior(state)),
        Layout(_health(state)),
    )
    return layout


def render_text(state: MonitorState, width: int = 120, height: int = 40) -> str:
    """The screen as plain text (tests, and anyone who wants a snapshot)."""
    console = Console(width=width, height=height, record=True, file=io.StringIO())
    console.print(render(state, width, height), height=height)
    text: str = console.export_text()
    return text


def run_screen(state: MonitorState, done: Callable[[], bool], header: str = "") -> None:
    """Draw ``state`` full-screen until ``done()``; the terminal is restored on exit."""
    console = Console()

    def frame() -> RenderableType:
        size = console.size
        return render(state, size.width, size.height, header)

    with Live(get_renderable=frame, console=console, screen=True, refresh_per_second=4):
        seen = -1
        while not done():
            seen = state.wait_change(seen, 0.25)
