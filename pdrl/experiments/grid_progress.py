"""Progress of a long training grid, with the time left.

The cells train in worker processes; each writes ``episodes.csv`` in its run directory one row per
episode (flushed). :class:`GridProgress` reads those rows every few seconds, so the bar moves
within a cell, starts at what an earlier, killed sweep already trained, and its time left comes
from the mean rate since this sweep started.
"""

from __future__ import annotations

import csv
import io
import threading
from collections.abc import Callable
from pathlib import Path

from tqdm.auto import tqdm


def last_row(path: Path, tail: int = 8192) -> dict[str, str] | None:
    """The last complete row of a CSV with a header line, as a dict; None when it has no row."""
    try:
        with open(path, "rb") as fh:
            header = fh.readline().decode()
            fh.seek(0, io.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - tail))
            lines = fh.read().decode(errors="replace").splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        if line.strip() and line.strip() != header.strip():
            row = next(csv.DictReader([header, line]), None)
            if row is not None and None not in row.values():
                return row
    return None


def run_progress(run_dir: Path, unit: str) -> int:
    """Episodes (``unit`` "episodes") or decisions ("timesteps") a run has logged."""
    row = last_row(run_dir / "episodes.csv")
    if row is None:
        return 0
    try:
        return int(float(row["episode" if unit == "episodes" else "timesteps"]))
    except (KeyError, ValueError):
        return 0


class GridProgress:
    """A bar over ``total`` units, its count read by ``count()`` every ``interval`` seconds in a
    thread. Use as a context manager; ``enabled=False`` shows nothing and reads nothing."""

    def __init__(self, count: Callable[[], int], total: int, *, unit: str = "ep", desc: str = "train",
                 enabled: bool = True, interval: float = 10.0) -> None:
        self.count, self.total, self.interval, self.enabled = count, total, interval, enabled
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.bar: tqdm | None = None
        self.unit, self.desc = unit, desc

    def __enter__(self) -> GridProgress:
        if self.enabled:
            start = min(self.count(), self.total)
            # smoothing 0: the rate (and the time left) is the mean since this sweep started
            self.bar = tqdm(total=self.total, initial=start, unit=self.unit, desc=self.desc, smoothing=0,
                            dynamic_ncols=True)
            self._thread = threading.Thread(target=self._poll, name="grid-progress", daemon=True)
            self._thread.start()
        return self

    def _poll(self) -> None:
        while not self._stop.wait(self.interval):
            self.refresh()

    def refresh(self) -> None:
        if self.bar is None:
            return
        n = min(self.count(), self.total)
        if n > self.bar.n:
            self.bar.update(n - self.bar.n)

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self.bar is not None:
            if exc[0] is None:
                self.refresh()
            self.bar.close()
