"""Generate the worlds an env will reset into next, in a background thread, while it is idle.

A reset in a fresh world costs several steps, and in a vector env every worker waits for the
slowest one, so under PPO the worlds cost more than their share. Yet each worker spends most of
PPO's time blocked, waiting for the learner: it trains on a core while the workers sit still.
The prefetcher uses that time. The env tells it which world seeds its next resets will draw (it
can read them off a copy of its generator, so the worlds and their order are the ones it would
have made anyway) and when it is inside a call; a daemon thread generates those worlds only once
the env has been idle for ``idle_s``, so that it does not take the interpreter from the steps of
a rollout.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Callable, Sequence

NICE = 19  # the thread's scheduling priority: it runs on cores nothing else wants
IDLE_S = 0.02  # idle time before the thread starts a world (a rollout's steps come faster)


class WorldPrefetcher[T]:
    """Makes ``make(seed)`` ahead for the seeds :meth:`want` names, while the owner is idle."""

    def __init__(self, make: Callable[[int], T], idle_s: float = IDLE_S) -> None:
        self._make = make
        self._idle_s = float(idle_s)
        self._cv = threading.Condition()
        self._wanted: list[int] = []
        self._ready: dict[int, T] = {}
        self._making: int | None = None
        self._in_call = False
        self._last_call = time.perf_counter()
        self._stopped = False
        self._thread = threading.Thread(target=self._run, name="rlnav-worlds", daemon=True)
        self._thread.start()

    def want(self, seeds: Sequence[int]) -> None:
        """The seeds the next resets will draw, soonest first; ready worlds of others go."""
        with self._cv:
            self._wanted = list(seeds)
            keep = set(self._wanted)
            self._ready = {s: v for s, v in self._ready.items() if s in keep}
            self._cv.notify_all()

    def take(self, seed: int) -> T | None:
        """The world of ``seed`` if it was made ahead (waiting for it if it is being made)."""
        with self._cv:
            while self._making == seed:
                self._cv.wait()
            return self._ready.pop(seed, None)

    def enter(self) -> None:
        """The owner starts a call (step or reset): start no world until it has been idle."""
        self._in_call = True  # plain stores: the thread polls them, a step pays no lock

    def leave(self) -> None:
        """The owner's call is over."""
        self._last_call = time.perf_counter()
        self._in_call = False

    def close(self) -> None:
        """Stop the thread after the world it is making, if any."""
        with self._cv:
            self._stopped = True
            self._cv.notify_all()

    def _next(self) -> int | None:
        return next((s for s in self._wanted if s not in self._ready), None)

    def _run(self) -> None:
        if hasattr(os, "setpriority"):  # Linux: per thread; the cores go to the learner first
            with contextlib.suppress(OSError):
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), NICE)
        while True:
            with self._cv:
                while True:
                    if self._stopped:
                        return
                    seed = self._next()
                    if seed is None:
                        self._cv.wait()  # want() and close() notify
                        continue
                    idle_for = time.perf_counter() - self._last_call
                    if not self._in_call and idle_for >= self._idle_s:
                        break
                    self._cv.wait(self._idle_s if self._in_call else self._idle_s - idle_for)
                self._making = seed
            try:
                made: T | None = self._make(seed)
            except Exception:  # the owner makes it again and reports the error
                made = None
            with self._cv:
                self._making = None
                if made is not None and seed in self._wanted:
                    self._ready[seed] = made
                self._cv.notify_all()
