"""A small progress bar for long work, drawn on stderr (or a stream given).

On a terminal it redraws one line; otherwise (logs, pipes, tests) it prints nothing
until the end, then one summary line, so captured output stays readable.
map_with_progress runs jobs over a process pool with the bar following the units of
work its workers report (worker_step)."""

from __future__ import annotations

import multiprocessing as mp
import sys
import time
from collections.abc import Callable
from contextlib import nullcontext


class Progress:
    def __init__(self, total: int, label: str, stream=None, width: int = 28):
        self.total, self.label, self.width = max(int(total), 0), label, width
        self.stream = stream or sys.stderr
        self.done = 0
        self.start = time.monotonic()
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __enter__(self) -> Progress:
        self._draw()
        return self

    def step(self, n: int = 1, note: str = "") -> None:
        self.done = min(self.total, self.done + n) if self.total else self.done + n
        self._draw(note)

    def _draw(self, note: str = "") -> None:
        if not self.tty:
            return
        if self.total:
            fill = int(round(self.done / self.total * self.width))
            bar = "#" * fill + "." * (self.width - fill)
            text = f"\r{self.label} [{bar}] {self.done}/{self.total} {self._left()}{note}"
        else:  # unknown total: a counter
            text = f"\r{self.label}: {self.done} {note}"
        self.stream.write(text[:120].ljust(120))
        self.stream.flush()

    def _left(self) -> str:
        """Time left at the rate so far, once there is a rate to go by."""
        took = time.monotonic() - self.start
        if not 0 < self.done < self.total or took < 1.0:
            return ""
        return f"~{(self.total - self.done) * took / self.done:.0f} s left "

    def __exit__(self, *exc) -> None:
        took = time.monotonic() - self.start
        if self.tty:
            self.stream.write("\r" + " " * 120 + "\r")
        count = f"{self.done}/{self.total}" if self.total else f"{self.done}"
        self.stream.write(f"{self.label}: {count} in {took:.1f} s\n")
        self.stream.flush()


_worker_counter = None  # in a pool worker of map_with_progress: the shared count of units


def _init_worker(counter, initializer: Callable[[], None] | None) -> None:
    global _worker_counter
    _worker_counter = counter
    if initializer is not None:
        initializer()


def worker_step(n: int = 1) -> None:
    """In a worker of map_with_progress: n more units of work done (elsewhere: nothing)."""
    if _worker_counter is not None:
        with _worker_counter.get_lock():
            _worker_counter.value += n


def map_with_progress(
    fn: Callable,
    jobs: list,
    workers: int,
    total: int,
    label: str | None,
    initializer: Callable[[], None] | None = None,
    stream=None,
) -> list:
    """fn over jobs in a pool of `workers` processes (each first runs initializer), in
    order, with a bar of `total` units that the workers report with worker_step (on
    stream, default stderr); label None: no bar."""
    if not jobs:
        return []
    ctx = mp.get_context("fork" if sys.platform != "win32" else "spawn")
    counter = ctx.Value("i", 0)
    with Progress(total, label, stream) if label is not None else nullcontext() as bar:
        pool = ctx.Pool(
            max(1, min(workers, len(jobs))),
            initializer=_init_worker,
            initargs=(counter, initializer),
        )
        try:
            pending = pool.map_async(fn, jobs, chunksize=1)
            while not pending.ready():
                pending.wait(0.2)
                if bar is not None:
                    bar.step(counter.value - bar.done)
            results = pending.get()
        except BaseException:
            pool.terminate()  # a failed job or Ctrl-C: stop the other workers now
            pool.join()
            raise
        # Done: the workers leave on their own. (Leaving the pool's `with` would
        # terminate them with SIGTERM, which a worker's own handler may turn into an
        # exit that waits on a lock another worker held.)
        pool.close()
        pool.join()
        return results
