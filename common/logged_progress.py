"""A rich progress bar that still reports when nobody watches a terminal.

Rich draws a progress bar only on a terminal; into a log or a pipe it writes nothing until
the end, so a 2-hour `oda imitate > log` looks dead. `LoggedProgress` is rich's `Progress`
that, with no terminal, prints one plain line per task every `every_s` seconds and one when
the task completes: `clone-1.safetensors …: 7/12 (3.2 min)`. On a terminal it is the bar.
"""

from __future__ import annotations

import math
import time

from rich.progress import Progress, TaskID


class LoggedProgress(Progress):
    def __init__(self, *columns, every_s: float = 30.0, **kwargs) -> None:
        super().__init__(*columns, **kwargs)
        self._plain = not self.console.is_terminal and not self.disable
        self._every_s = every_s
        self._next_line: dict[TaskID, float] = {}

    def update(self, task_id: TaskID, **kwargs) -> None:
        super().update(task_id, **kwargs)
        self._log(task_id)

    def advance(self, task_id: TaskID, advance: float = 1) -> None:
        super().advance(task_id, advance)
        self._log(task_id)

    def _log(self, task_id: TaskID) -> None:
        if not self._plain:
            return
        task = next(t for t in self.tasks if t.id == task_id)
        done = task.total is not None and task.completed >= task.total
        due = self._next_line.get(task_id, 0.0)
        if due == math.inf or (time.monotonic() < due and not done):
            return  # already reported complete, or not yet time for a line
        self._next_line[task_id] = math.inf if done else time.monotonic() + self._every_s
        total = f"/{task.total:.0f}" if task.total is not None else ""
        minutes = (task.elapsed or 0.0) / 60
        line = f"{task.description}: {task.completed:.0f}{total} ({minutes:.1f} min)"
        self.console.print(line, soft_wrap=True)  # one line in the log, however long
