"""Progress of a campaign on stderr: a tqdm bar with rate and ETA on a terminal, a plain line now and then otherwise
(CI logs, files), each with the survival rate so far."""

from __future__ import annotations

import sys
import time
from typing import TextIO

from fcsim.progress import format_duration

LINE_EVERY_S = 10.0  # not a terminal: a line at most this often (and at every tenth of the campaign)


class CampaignProgress:
    def __init__(self, label: str, total: int, done: int = 0, stream: TextIO | None = None) -> None:
        self.label = label
        self.total = total
        self.done = done
        self.survived = 0
        self.flown = 0
        self.stream = stream or sys.stderr
        self._start = time.monotonic()
        self._last_line = self._start
        self._last_tenth = -1
        self._bar = None
        if _is_terminal(self.stream):
            import tqdm

            tqdm.tqdm.monitor_interval = 0  # no monitor thread: the local pool forks its workers
            self._bar = tqdm.tqdm(total=total, initial=done, desc=label, unit="case", file=self.stream,
                                  dynamic_ncols=True, smoothing=0.05)

    def update(self, row: dict) -> None:
        self.done += 1
        self.flown += 1
        self.survived += bool(row.get("survived"))
        if self._bar is not None:
            self._bar.set_postfix_str(f"survived {self.survival_text()}", refresh=False)
            self._bar.update(1)
            return
        now = time.monotonic()
        tenth = int(10 * self.done / max(self.total, 1))
        if now - self._last_line >= LINE_EVERY_S or tenth != self._last_tenth or self.done == self.total:
            self._last_line, self._last_tenth = now, tenth
            self.stream.write(self.line(now) + "\n")
            self.stream.flush()

    def survival_text(self) -> str:
        return f"{100.0 * self.survived / self.flown:.1f} %" if self.flown else "-"

    def line(self, now: float | None = None) -> str:
        elapsed = (time.monotonic() if now is None else now) - self._start
        rate = self.flown / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        eta = format_duration(left) if left == left else "--:--"
        return (f"{self.label}: {self.done}/{self.total} cases ({100.0 * self.done / max(self.total, 1):.0f} %), "
                f"{rate * 60:.0f} cases/min, elapsed {format_duration(elapsed)}, ETA {eta}, "
                f"survived {self.survival_text()}")

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _is_terminal(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False
