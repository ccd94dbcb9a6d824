"""The host tools' progress bar and the process pool that reports to it."""

from __future__ import annotations

import io
import os

from patterntrack_cli.progress import Progress, map_with_progress, worker_step

_pid_marker = None  # set by _mark in each pool worker


def _mark() -> None:
    global _pid_marker
    _pid_marker = os.getpid()


def _square_in_steps(n: int) -> tuple[int, bool]:
    for _ in range(n):
        worker_step()
    return n * n, _pid_marker == os.getpid()


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_pool_keeps_job_order_runs_the_initializer_and_counts_every_step():
    out = io.StringIO()
    jobs = [3, 1, 4, 1, 5]
    got = map_with_progress(_square_in_steps, jobs, 2, sum(jobs), "squares", _mark, stream=out)
    assert [v for v, _ in got] == [9, 1, 16, 1, 25]
    assert all(initialised for _, initialised in got)
    # Not a terminal: one summary line at the end, with every step the workers reported.
    lines = out.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("squares: 14/14 in ")


def test_pool_without_jobs_draws_nothing():
    out = io.StringIO()
    assert map_with_progress(_square_in_steps, [], 2, 0, "none", stream=out) == []
    assert out.getvalue() == ""


def test_bar_on_a_terminal_redraws_one_line_and_says_how_long_is_left(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr("patterntrack_cli.progress.time.monotonic", lambda: clock[0])
    tty = _Tty()
    with Progress(10, "work", tty) as bar:
        bar.step(2)  # no time has passed: no rate to go by yet
        assert "left" not in tty.getvalue().split("\r")[-1]
        clock[0] += 4.0
        bar.step(2)  # 4 of 10 in 4 s: 6 s to go
        assert "4/10 ~6 s left" in tty.getvalue().split("\r")[-1]
    assert "\n" not in tty.getvalue().rstrip("\n")  # redrawn in place until the summary
    assert tty.getvalue().endswith("work: 4/10 in 4.0 s\n")
