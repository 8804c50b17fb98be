"""Host-wide slots for speculation workers: one bounded pool per host, sized to the cores.

Every agent process on a host forks its own workers (:mod:`services.worker`); without a
bound, P agent processes speculating together run 3 P alternates at once on the host's
cores. A worker may run a job only while its parent holds one of the host's N slots: N
lock files in one directory under ``/dev/shm`` (``orgsearch-slots``, shared by every
agent process and run on the host), each taken with an exclusive ``flock``. The kernel
drops a lock when its holder exits, so a killed agent process leaves no slot taken.

A parent never waits for a slot while it holds a worker whose result it has not read
(the worker could block on a full pipe): :meth:`HostSlots.run` starts workers while
slots are free, and otherwise reads the oldest running one's result first; it blocks
(polling every ``poll_s``) only when it holds none.

N defaults to the host's cores (``os.cpu_count()``); ``ORGSEARCH_SPEC_WORKERS`` sets
it (a positive integer). Every process sharing the directory must use the same N: a
process with a smaller N only uses the first N slots.
"""

from __future__ import annotations

import fcntl
import logging
import os
import time
from pathlib import Path

__all__ = ["HostSlots", "host_slots", "slot_count", "positive_int_env"]

log = logging.getLogger("orgsearch.worker")

#: the directory of the host's slot files, under the shared-memory root
SLOTS_DIR = "orgsearch-slots"


def positive_int_env(name: str, default: int, env: dict | None = None) -> int:
    """The positive integer in environment variable ``name``, ``default`` if it is unset or
    empty; a ValueError naming the variable otherwise."""
    env = os.environ if env is None else env
    raw = env.get(name)
    if raw is None or raw == "":
        return default
    try:
        n = int(raw)
    except ValueError:
        raise ValueError(f"{name} must be a positive integer, got {raw!r}") from None
    if n < 1:
        raise ValueError(f"{name} must be a positive integer, got {raw!r}")
    return n


def slot_count(env: dict | None = None) -> int:
    """N: ``ORGSEARCH_SPEC_WORKERS`` if set, else the host's cores."""
    return positive_int_env("ORGSEARCH_SPEC_WORKERS", max(1, os.cpu_count() or 1), env)


class HostSlots:
    """N slots in ``directory`` (created if missing, world-writable so that agents of
    different users on one host share it)."""

    def __init__(self, n: int, directory: str | Path, poll_s: float = 0.002):
        if n < 1:
            raise ValueError(f"a host has at least one worker slot, got {n}")
        self.n, self.dir, self.poll_s = int(n), Path(directory), float(poll_s)
        self.dir.mkdir(parents=True, exist_ok=True)
        try:
            os.chmod(self.dir, 0o1777)
        except PermissionError:  # made by another user: theirs to set
            pass
        self.peak = 0  # the most slots this object held at once
        self.waits = 0  # times a worker waited for a slot
        self._held: dict[int, int] = {}  # slot -> fd

    def try_acquire(self) -> int | None:
        """A free slot, taken; None if all are held (by anyone on the host)."""
        start = os.getpid() % self.n  # processes start their search at different slots
        for k in range(self.n):
            slot = (start + k) % self.n
            if slot in self._held:
                continue
            fd = os.open(self.dir / f"slot-{slot}", os.O_RDONLY | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                continue
            self._held[slot] = fd
            self.peak = max(self.peak, len(self._held))
            return slot
        return None

    def acquire(self, timeout_s: float | None = None) -> int:
        """A slot, waiting for one (only call it holding none whose worker is unread)."""
        end = None if timeout_s is None else time.monotonic() + timeout_s
        slot = self.try_acquire()
        if slot is None:
            self.waits += 1
        while slot is None:
            if end is not None and time.monotonic() > end:
                raise TimeoutError(f"no speculation worker slot free in {self.dir} for {timeout_s} s")
            time.sleep(self.poll_s)
            slot = self.try_acquire()
        return slot

    def release(self, slot: int) -> None:
        fd = self._held.pop(slot)
        try:
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)

    def held(self) -> int:
        return len(self._held)

    def run(self, payloads: list, start, finish) -> list:
        """``start(payload)`` -> a handle for each payload, each under a slot;
        ``finish(handle)`` -> its result (read and reaped). Results in payload order.
        Every started worker is finished, also when another fails (the first error is
        raised after)."""
        out: list = [None] * len(payloads)
        running: list[tuple[int, object, int]] = []  # (index, handle, slot), oldest first
        error: BaseException | None = None
        todo = list(range(len(payloads)))
        try:
            while todo or running:
                while todo and error is None:
                    slot = self.try_acquire()
                    if slot is None:
                        if running:
                            self.waits += 1
                            break  # read the oldest first: it frees a slot
                        slot = self.acquire()
                    i = todo.pop(0)
                    try:
                        running.append((i, start(payloads[i]), slot))
                    except BaseException:
                        self.release(slot)
                        raise
                if not running:
                    break
                i, handle, slot = running.pop(0)
                try:
                    out[i] = finish(handle)
                except BaseException as e:  # noqa: BLE001 - the rest are still reaped
                    error = error or e
                finally:
                    self.release(slot)
        finally:
            for _, handle, slot in running:  # only on an error in start: reap what runs
                try:
                    finish(handle)
                except BaseException:  # noqa: BLE001
                    pass
                self.release(slot)
        if error is not None:
            raise error
        return out


def host_slots(root: str | Path, fallback: str | Path | None = None) -> HostSlots:
    """The host's slots under ``root`` (the shared-memory root of the workers' files;
    ``fallback`` if ``root`` cannot hold the directory), N from :func:`slot_count`."""
    n = slot_count()
    if fallback is None:
        return HostSlots(n, Path(root) / SLOTS_DIR)
    try:
        return HostSlots(n, Path(root) / SLOTS_DIR)
    except OSError as e:
        log.warning("speculation worker slots: %s; using %s", e, fallback)
    return HostSlots(n, Path(fallback) / SLOTS_DIR)
