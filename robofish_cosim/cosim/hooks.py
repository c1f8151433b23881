"""The master's hooks: functions called between communication steps (`Hook`), where the
next stretch of uninterrupted steps stops (`next_stop`), and the hooks due after it
(`run_due_hooks`)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence


@dataclass
class Hook:
    """Called after step `first` and then every `every` steps (every = 0: only once)."""
    fn: Callable[[Any], None]
    every: int
    first: int
    next_step: int = 0

    def schedule(self, step_index: int) -> None:
        """Next firing strictly after `step_index` (also after a restore to an earlier step)."""
        if step_index < self.first:
            self.next_step = self.first
        elif self.every == 0:
            self.next_step = 1 << 62
        else:
            self.next_step = self.first + ((step_index - self.first) // self.every + 1) * self.every


def next_stop(hooks: Sequence[Hook], step_index: int, end: int) -> int:
    """The step the stretch from `step_index` runs to: `end`, or the first step after
    which a hook is due (at least one step on)."""
    stop = end
    for hk in hooks:
        if hk.next_step < stop:
            stop = max(hk.next_step, step_index + 1)
    return stop


def run_due_hooks(hooks: list[Hook], master: Any) -> None:
    """Call every hook due at the master's step (each rescheduled first)."""
    for hk in list(hooks):
        if hk.next_step <= master.step_index:
            hk.schedule(master.step_index)
            hk.fn(master)
