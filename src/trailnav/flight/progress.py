"""Live terminal progress for flights (rich): distance along the trail, autonomy, overrides, real-time factor."""

from __future__ import annotations

from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn


@contextmanager
def flight_progress(label: str, goal_m: float, console: Console | None = None, enabled: bool = True):
    """Yields a callback for ``SimFlight(progress=...)``; a no-op when disabled (e.g. under --json)."""
    if not enabled:
        yield None
        return
    columns = (TextColumn("[bold]{task.description}"), BarColumn(bar_width=16),
               TextColumn("{task.completed:5.0f}/{task.total:.0f} m"), TextColumn("{task.fields[status]}"),
               TimeElapsedColumn())
    with Progress(*columns, console=console or Console(stderr=True), transient=False) as prog:
        task = prog.add_task(label, total=goal_m, status="taking off")

        def update(info: dict) -> None:
            rtf = info["t"] / info["wall_s"] if info.get("wall_s") else 0.0
            status = (f"{info['t']:5.0f} s  auto {info['autonomy_pct']:5.1f}%  ov {info['overrides']}  "
                      f"x{rtf:.2f} RT")
            prog.update(task, completed=min(max(info["distance_m"], 0.0), goal_m), status=status)

        yield update
        prog.update(task, completed=prog.tasks[0].completed)
