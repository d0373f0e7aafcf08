"""A crew: the calling thread and a few Python helper threads share one call's jobs.

Why not numba's own parallel loop: on the 2-vCPU KVM machine this project is built on, a
sleeping thread is slow to wake. numba's workqueue threads sleep between launches, and
the calling thread only hands the jobs out and waits: a 1,150-step LIF/pair population
call measured 2.9-4.0 ms median there (1.3 ms when the threads spin, as numba's OpenMP
pool does; but spinning threads slowed runs side by side 4x, docs/benchmarks.md). Here
the caller starts on the jobs at once and helpers join when they wake; every member runs
one GIL-free numba call that takes job numbers from a shared atomic counter until none
is left (``numba_backend._kernel_take``). A late helper costs nothing but its share of
the speed-up, and no thread spins (1.73 ms for that call, same run).

Each job writes only its own rows of the output, so results do not depend on who ran
which job. Calls from several threads at once are serialised (one call's helpers at a
time). After ``fork`` the child gets a fresh, empty crew (threads do not survive a fork,
and a lock held by a parent's thread would stay held in the child).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable


class Crew:
    """Helper threads (started on demand) that join the caller on each call."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._call = threading.Lock()  # one call at a time
        self._threads: list[threading.Thread] = []
        self._round = 0
        self._fn: Callable[[], None] | None = None
        self._slots = 0  # helpers that may still join the current call
        self._busy = 0
        self._error: BaseException | None = None

    def _grow(self, helpers: int) -> None:
        while len(self._threads) < helpers:
            t = threading.Thread(target=self._serve, name=f"crew-{len(self._threads)}",
                                 daemon=True)  # fmt: skip
            t.start()  # (kept only once started)
            self._threads.append(t)

    def _serve(self) -> None:
        seen = 0
        while True:
            with self._cv:
                while self._round == seen:
                    self._cv.wait()
                seen, fn = self._round, self._fn
                if fn is None or self._slots <= 0:  # call over, or enough members
                    continue
                self._slots -= 1
                self._busy += 1
            error = None
            try:
                fn()
            except BaseException as exc:  # handed to the caller, which re-raises it
                error = exc
            fn = None  # (let the call's arrays go)
            with self._cv:
                self._busy -= 1
                if error is not None and self._error is None:
                    self._error = error
                self._cv.notify_all()
            error = None

    def run(self, fn: Callable[[], None], threads: int) -> None:
        """Run ``fn`` on the caller and on up to ``threads - 1`` helpers at once, and return
        when every member that started has returned (re-raising the first error). ``fn``
        must share its work by itself (the kernels take jobs from an atomic counter), so
        that however many members run it, every job is done once."""
        if threads <= 1:
            fn()
            return
        with self._call:
            self._grow(threads - 1)
            try:
                with self._cv:
                    self._fn, self._slots, self._error = fn, threads - 1, None
                    self._round += 1
                    self._cv.notify_all()
                fn()
            finally:
                with self._cv:
                    self._fn, self._slots = None, 0  # helpers that wake now stay out
                    while self._busy:
                        self._cv.wait()
                    error, self._error = self._error, None
            if error is not None:
                raise error


_crew = Crew()


def run(fn: Callable[[], None], threads: int) -> None:
    """:meth:`Crew.run` on the process's crew."""
    _crew.run(fn, threads)


def _fresh_after_fork() -> None:
    global _crew
    _crew = Crew()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_fresh_after_fork)
