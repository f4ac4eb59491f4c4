"""Progress bars for the command line: one rich bar per stage, with rate and ETA (simulated seconds)."""

from __future__ import annotations

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


class RichStageProgress:
    """Implements :class:`vppsim.engine.backend.StageProgress` with rich; prints to stderr."""

    def __init__(self) -> None:
        self._progress = Progress(
            TextColumn("{task.description:<11}"),
            BarColumn(),
            TextColumn("{task.completed:.4g}/{task.total:.4g} s simulated"),
            TextColumn("{task.fields[rate]}"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=Console(stderr=True),
            transient=False,
        )
        self._task = None

    def __enter__(self) -> RichStageProgress:
        self._progress.start()
        return self

    def __exit__(self, *exc) -> None:
        self._progress.stop()

    def start_stage(self, name: str, total: float, unit: str) -> None:
        if self._task is not None and self._progress.tasks[self._task].description == name:
            self._progress.update(self._task, total=total)
            return
        self._task = self._progress.add_task(name, total=max(total, 1e-12), rate="")

    def advance_to(self, done: float) -> None:
        if self._task is None:
            return
        task = self._progress.tasks[self._task]
        elapsed = task.elapsed or 0.0
        rate = f"{done / elapsed:.3g} s/s" if elapsed > 0 else ""
        self._progress.update(self._task, completed=min(done, task.total or done), rate=rate)

    def end_stage(self) -> None:
        if self._task is not None:
            task = self._progress.tasks[self._task]
            self._progress.update(self._task, total=task.completed or task.total, completed=task.completed)
        self._task = None
