"""Progress of a run of trials: one tracker for every command, on tqdm.

A :class:`Progress` counts trials done of those planned. It draws a tqdm bar (on stderr, when
asked) and writes a line per finished chunk to ``say`` (the CLI prints them on stderr) with the
count and the time left at this run's rate (trials taken over from a resumed folder count as
done, not toward the rate). The plan may grow or shrink while it runs (:attr:`Progress.total`:
a certificate's bisection skips points it does not need).

Example:
  >>> lines = []
  >>> p = Progress(10, say=lines.append, label="sweep: ")
  >>> p.advance(4)
  >>> lines[-1].startswith("sweep: 4/10 trials")
  True
"""

from __future__ import annotations

import time
from collections.abc import Callable

from tqdm.auto import tqdm


class Progress:
    """Trials done of ``total``: a tqdm bar (``bar``) and lines to ``say``.

    Args:
      total: the trials planned (may be changed later through :attr:`total`).
      say: called with one line per :meth:`advance` and :meth:`resumed` (None: no lines).
      label: the lines' prefix, and the bar's description.
      bar: draw a tqdm bar on stderr.
      unit: what is counted (``"trial"``; a certificate counts ``"rollout"``).
    """

    def __init__(
        self, total: int, say: Callable[[str], None] | None = None, label: str = "", bar: bool = False, unit="trial"
    ):
        self.say, self.label, self.unit = say, label, unit
        self.resumed_from = 0
        self.bar = tqdm(total=total, unit=unit, disable=not bar, desc=label.rstrip(": ") or None, smoothing=0)
        self._t0 = time.monotonic()
        self._total = int(total)
        self.done = 0

    @property
    def total(self) -> int:
        """The trials planned."""
        return self._total

    @total.setter
    def total(self, value: int) -> None:
        self._total = int(value)
        self.bar.total = self._total
        self.bar.refresh()

    def elapsed(self) -> float:
        """Seconds since the tracker started."""
        return time.monotonic() - self._t0

    def left_s(self) -> float:
        """The time left (s) at this run's rate (NaN before the first trial of this run)."""
        ran = self.done - self.resumed_from
        if ran <= 0:
            return float("nan")
        return self.elapsed() / ran * max(self._total - self.done, 0)

    def resumed(self, chunks: int, n_chunks: int, trials: int) -> None:
        """``trials`` already done in a resumed folder (``chunks`` of its ``n_chunks``): counted,
        not toward the rate. Once per resumed folder (one per share of a sweep over workers)."""
        self.done += trials
        self.resumed_from += trials
        self._t0 = time.monotonic()
        self.bar.update(trials)
        if self.say is not None:
            self.say(
                f"{self.label}resuming: {chunks} of {n_chunks} chunks done ({self.done}/{self._total} {self.unit}s)"
            )

    def advance(self, n: int, what: str = "") -> None:
        """``n`` more trials done (``what``: a word on what ended, put before the count)."""
        self.done += int(n)
        self.bar.update(int(n))
        if self.say is not None:
            left = self.left_s()
            eta = f"about {left:.0f} s left" if left == left else "time left unknown"
            self.say(f"{self.label}{what}{self.done}/{self._total} {self.unit}s ({self.elapsed():.0f} s; {eta})")

    def chunk(self, i: int, data: dict) -> None:
        """A sweep's ``on_chunk`` hook: chunk ``i`` ended with ``data`` (name → per-trial arrays)."""
        self.advance(len(data["outcome"]), f"chunk {i}: ")

    def close(self) -> None:
        """End the bar."""
        self.bar.close()
