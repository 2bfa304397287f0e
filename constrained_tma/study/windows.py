"""Sliding windows over a recording: which samples each batch estimate uses, and the time its
state refers to.

The recording's duration is ``N T``: from its first sample to one median sample interval ``T``
past its last (the paper's window of N samples at T is ``N T``, 600 s for 100 samples at 6 s).
Window ``j`` starts at ``t_first + j * step`` and holds the samples with
``start <= t < start + window`` (times to ``TIME_RTOL`` of the duration), so a window of
``n T`` holds n samples; windows are taken while ``start + window`` does not pass the duration's
end, so each is full. A window at least as long as the recording is one window of every sample:
the single batch estimate. Where the steps leave the recording's end out (the step does not
divide the rest), one more window ends at the duration's end, said so in a note, so that the
latest samples are estimated. A window with fewer than ``MIN_SAMPLES`` samples (eq. 4.2 needs
more than 4 delays, and a gap may leave fewer) is skipped, and said so. The step defaults to a
quarter of the window; a step without a window is refused.

The state's time (``at``): the window's first sample (``"start"``, the Problem's own t = 0,
eq. 4.1 with k0 = 0), its last (``"end"``: the latest estimate, what a tracker reports, the
default), or the sample nearest its middle (``"middle"``: the least uncertain).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["AT", "MIN_SAMPLES", "Window", "reference_index", "windows"]

AT = ("end", "middle", "start")
MIN_SAMPLES = 3
TIME_RTOL = 1e-9


@dataclass(frozen=True)
class Window:
    """Window ``number``: its samples ``first``..``last`` (inclusive indices into the recording)."""

    number: int
    first: int
    last: int

    @property
    def index(self) -> slice:
        return slice(self.first, self.last + 1)

    @property
    def samples(self) -> int:
        return self.last - self.first + 1


def _positive_seconds(name: str, value) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a positive, finite number of seconds, got {value!r}")
    return value


def windows(times, window_s: float | None = None, step_s: float | None = None) -> tuple[list[Window], list[str]]:
    """``(windows, notes)`` over the sample ``times`` (s, increasing): module docstring.
    ``window_s`` None: the whole recording; ``step_s`` None: a quarter of the window."""
    times = np.asarray(times, dtype=float)
    if times.size < MIN_SAMPLES:
        raise ValueError(f"{times.size} samples: an estimate needs at least {MIN_SAMPLES} (more than 4 delays)")
    interval = float(np.median(np.diff(times)))
    end = float(times[-1]) + interval                    # the duration's end, t_first + N T
    tol = TIME_RTOL * max(end - float(times[0]), 1.0)
    if window_s is None and step_s is not None:
        raise ValueError(f"--step {step_s:g} s needs --window (without it the whole recording is one window)")
    if window_s is None or float(window_s) >= end - float(times[0]) - tol:
        notes = []
        if window_s is not None:
            _positive_seconds("--window", window_s)
            notes.append(f"--window {float(window_s):g} s is at least the recording's {end - times[0]:g} s: one "
                         "window of every sample")
        return [Window(0, 0, times.size - 1)], notes
    window = _positive_seconds("--window", window_s)
    step = window / 4.0 if step_s is None else _positive_seconds("--step", step_s)
    starts = list(times[0] + step * np.arange(int(np.floor((end - window - times[0] + tol) / step)) + 1))
    if starts[-1] + window < end - tol:         # the steps leave the end out: one more window ends there
        starts.append(end - window)
        notes = [f"--step {step:g} s leaves the recording's end out: a last window from {end - window:g} s to "
                 f"{end:g} s is added"]
    else:
        notes = []
    if step > window:
        notes.append(f"--step {step:g} s is longer than --window {window:g} s: the samples between windows are "
                     "not estimated")
    out = []
    for start in starts:
        first = int(np.searchsorted(times, start - tol, side="left"))
        last = int(np.searchsorted(times, start + window - tol, side="left")) - 1
        if last - first + 1 >= MIN_SAMPLES:
            out.append(Window(len(out), first, last))
        else:
            notes.append(f"window from {start:g} s to {start + window:g} s holds {max(last - first + 1, 0)} "
                         f"samples (fewer than {MIN_SAMPLES}): skipped")
    if not out:
        raise ValueError(f"--window {window:g} s: no window holds {MIN_SAMPLES} samples or more")
    return out, notes


def reference_index(window: Window, times, at: str = "end") -> int:
    """The recording's index of the sample the window's state refers to (module docstring)."""
    if at not in AT:
        raise ValueError(f"--at must be one of {', '.join(AT)}, got {at!r}")
    if at == "start":
        return window.first
    if at == "end":
        return window.last
    times = np.asarray(times, dtype=float)[window.index]
    middle = 0.5 * (times[0] + times[-1])
    return window.first + int(np.argmin(np.abs(times - middle)))
