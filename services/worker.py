"""The speculation worker: one alternate of one speculation, in a short-lived process.

A job is msgpack (:mod:`schemas.codec`): the scenario, the ORG's serialized state, the
world snapshot, the experiment and the number of steps. The worker rebuilds the sonar
table (the analytic model takes milliseconds), runs
:func:`org_agent.speculation.run_alternate` with the ``world`` library in-process and
answers with the score, the knowledge, the experiment and its wall time, then exits.

Two ways to start one, same bytes in and out:

- ``orgsearch services worker`` / ``python -m services.worker``: job on stdin, result on
  stdout (any language or host can drive it; :func:`spawn_runner`);
- :func:`pool_runner`: ``run --local`` with ``speculation.processes``, a process pool;
- :func:`fork_runner` (the agent service's default): worker processes forked from the
  agent process's multiprocessing fork server (one for all the vessels it hosts: the
  vessels share the runner) that has imported ``world`` and ``org_agent`` once, so a
  worker starts in milliseconds instead of the ~0.3 s of a new interpreter importing
  numpy, and has run one small alternate (:mod:`services.worker_warmup`), so a worker
  inherits warm code; the job and result travel over a pipe. A worker runs a job only
  while its parent holds one of the host's N worker slots (N = the cores;
  :mod:`services.worker_slots`), so the host's agent processes share one bounded pool.
  A worker serves up to ``ORGSEARCH_SPEC_JOBS`` jobs (default 256; 1: a new process per
  alternate) one after another, then exits and the next job gets a new one. Every job
  builds its own ORG and world from its bytes and files (:func:`run_job`): what one
  alternate changed never reaches another (``world`` and ``org_agent`` keep no
  module-level state), so a reused worker gives the same results as a new one, bit for
  bit; it saves the fork, the exit and the first run's copy-on-write faults, about a
  third of an alternate's CPU (docs/notes-host.md, stop 24).

Why not over Zenoh: a worker lives for one job of a few tens of milliseconds and talks
to its parent only; a pipe needs no session, no router round trip and no key space.
This module imports no zenoh, so the fork server stays single-threaded.

Shared arrays (:func:`fork_runner`): the grid-sized parts of a job do not travel in the
pipe. The runner writes them into files of a private directory under ``/dev/shm``
(:class:`SharedArrays`, owned by the agent process, removed when it ends) and the job
carries a reference (path, size, dtype / shape / offset per array) plus the small parts:

- the world snapshot, once per iteration: the vessels of a process speculate on the same
  snapshot object (the agent process fetches it once), so its file is written for the
  first speculation of the iteration and dropped when another snapshot arrives;
- the big arrays of the ORG state (its internal map), once per speculation: the
  unchanged ORG and its alternates share them; the file goes when the speculation ends;
- the sonar table, once per runner.

A worker maps the files (:func:`attach`): the snapshot and the ORG state copy-on-write
(``MAP_PRIVATE``: the alternate's world writes into private copies of the pages it
changes, the file is never written, and every alternate starts from the same state),
the table read-only. ``job_to_bytes`` / :func:`spawn_runner` still send everything in
the bytes (a worker on another host has no ``/dev/shm`` of ours); :func:`run_job` takes
both forms and the results are the same.
"""

from __future__ import annotations

import atexit
import logging
import math
import mmap
import os
import shutil
import subprocess
import sys
import tempfile
import time
import weakref
from pathlib import Path

import numpy as np

from org_agent.speculation import Experiment, SpecJob, SpecResult, run_alternate
from schemas.codec import decode, encode
from schemas.scenario import Scenario
from services.worker_slots import host_slots, positive_int_env
from world.sonar import build_sonar
from world.sonar.table import SETable
from world.world import VesselState, WorldSnapshot

__all__ = ["jobs_per_worker", "JOBS_PER_WORKER", "job_to_bytes", "shared_job_to_bytes", "run_job",
           "result_from_bytes", "fork_runner", "spawn_runner", "pool_runner", "main", "SharedArrays", "SharedError",
           "attach", "shm_root", "sweep_stale", "SHM_PREFIX"]

log = logging.getLogger("orgsearch.worker")

#: the name of every shared-array directory starts with this, then the owner's pid
SHM_PREFIX = "orgsearch-shm-"
#: arrays of an ORG state at least this big go into the shared file (the internal map)
SHARE_MIN_BYTES = 1 << 16
_ALIGN = 64
_KINDS = "biuf"


class SharedError(ValueError):
    """A shared-array reference that cannot be mapped (malformed, or its file is gone)."""


def shm_root() -> Path:
    """``/dev/shm`` (memory, not disk) where there is one, else the temporary folder."""
    p = Path("/dev/shm")
    return p if p.is_dir() and os.access(p, os.W_OK | os.X_OK) else Path(tempfile.gettempdir())


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale(root: Path | None = None) -> list[Path]:
    """Remove this user's shared-array directories whose owner process is gone (one
    killed by SIGKILL cannot remove its own); returns what was removed."""
    root = Path(root) if root is not None else shm_root()
    gone = []
    try:
        entries = list(root.iterdir())
    except OSError:
        return gone
    for d in entries:
        if not d.name.startswith(SHM_PREFIX):
            continue
        pid = d.name[len(SHM_PREFIX):].split("-", 1)[0]
        try:
            st = d.lstat()
        except OSError:
            continue
        if pid.isdigit() and st.st_uid == os.getuid() and d.is_dir() and not d.is_symlink() and not _alive(int(pid)):
            shutil.rmtree(d, ignore_errors=True)
            gone.append(d)
    return gone


class SharedArrays:
    """Files of arrays for the speculation workers, owned by the process that made them.

    One private directory (0700) ``<root>/orgsearch-shm-<pid>-<tag>-<random>`` per store,
    unique per process and run; :meth:`put` writes a set of named arrays into one file of
    it (0400, each array at an offset aligned to 64 bytes) and returns its reference;
    :meth:`drop` removes a file, :meth:`close` the directory. The owner closes it when it
    ends (``close``, and at interpreter exit: ``orgsearch services agent`` turns SIGTERM
    and SIGINT into an orderly exit); a child it forked never does. Directories left by
    an owner killed outright (SIGKILL) are removed by the next store made on the machine
    by the same user (:func:`sweep_stale`)."""

    def __init__(self, tag: str = "", root: str | Path | None = None):
        root = Path(root) if root is not None else shm_root()
        sweep_stale(root)
        self.owner = os.getpid()
        safe = "".join(c if c.isalnum() or c in "_-" else "_" for c in str(tag))[:40]
        self.dir = Path(tempfile.mkdtemp(prefix=f"{SHM_PREFIX}{self.owner}-{safe}-", dir=root))
        self.files = 0  # files written
        self.bytes = 0  # bytes written
        self._seq = 0
        atexit.register(self.close)

    def put(self, name: str, arrays: dict[str, np.ndarray]) -> dict:
        """Write ``arrays`` into a new file named after ``name``; its reference."""
        if self.dir is None:
            raise SharedError("this store of shared arrays is closed")
        self._seq += 1
        path = self.dir / f"{self._seq:06d}-{name}.bin"
        spec, off = {}, 0
        try:
            f = open(path, "xb")
        except OSError as e:
            raise SharedError(f"cannot write shared arrays {path}: {e.strerror}") from None
        try:
            for key, a in arrays.items():
                a = np.ascontiguousarray(a)
                if a.dtype.kind not in _KINDS:
                    raise SharedError(f"cannot share array {key!r} of dtype {a.dtype}")
                pad = -off % _ALIGN
                if pad:
                    f.write(b"\0" * pad)
                    off += pad
                spec[key] = [a.dtype.str, list(a.shape), off]
                if a.size:
                    a.tofile(f)
                off += a.nbytes
            f.close()
        except BaseException as e:  # a full /dev/shm, say: no half-written file stays
            f.close()
            path.unlink(missing_ok=True)
            if isinstance(e, OSError):
                raise SharedError(f"cannot write shared arrays {path}: {e.strerror or e}") from None
            raise
        os.chmod(path, 0o400)
        self.files += 1
        self.bytes += off
        return {"path": str(path), "size": off, "arrays": spec}

    def drop(self, ref: dict | None) -> None:
        if ref is not None:
            try:
                os.unlink(ref["path"])
            except FileNotFoundError:
                pass

    def close(self) -> None:
        if self.dir is None or os.getpid() != self.owner:
            return
        shutil.rmtree(self.dir, ignore_errors=True)
        self.dir = None
        atexit.unregister(self.close)


def attach(ref, writable: bool = False) -> dict[str, np.ndarray]:
    """The arrays of a :meth:`SharedArrays.put` reference, mapped from its file:
    ``writable``: copy-on-write (a write changes a private copy of the page, never the
    file); else read-only (a write raises). SharedError names what is wrong."""
    if not isinstance(ref, dict) or not isinstance(ref.get("path"), str) or type(ref.get("size")) is not int \
            or not isinstance(ref.get("arrays"), dict):
        raise SharedError("a shared-array reference needs a path, a size and its arrays")
    path, size = ref["path"], ref["size"]
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        raise SharedError(f"shared arrays {path} are gone (the agent process that wrote them removed them "
                          f"or has ended)") from None
    except OSError as e:
        raise SharedError(f"cannot open shared arrays {path}: {e.strerror}") from None
    try:
        have = os.fstat(fd).st_size
        if have != size:
            raise SharedError(f"shared arrays {path} hold {have} bytes, the reference says {size}")
        mm = mmap.mmap(fd, size, access=mmap.ACCESS_COPY if writable else mmap.ACCESS_READ) if size else None
    finally:
        os.close(fd)
    out = {}
    for key, spec in ref["arrays"].items():
        if not (isinstance(spec, list) and len(spec) == 3 and isinstance(spec[0], str) and type(spec[2]) is int):
            raise SharedError(f"shared array {key!r} of {path}: expected [dtype, shape, offset], got {str(spec)[:80]}")
        try:
            dt = np.dtype(spec[0])
        except (TypeError, ValueError) as e:
            raise SharedError(f"shared array {key!r} of {path}: {e}") from None
        if dt.kind not in _KINDS:
            raise SharedError(f"shared array {key!r} of {path}: dtype {dt} is not allowed")
        shape = spec[1]
        if not (isinstance(shape, list) and len(shape) <= 32 and all(type(n) is int and n >= 0 for n in shape)):
            raise SharedError(f"shared array {key!r} of {path}: malformed shape {str(shape)[:80]}")
        count = math.prod(shape)  # Python integers: the file's size bounds it below
        off = spec[2]
        if off < 0 or off % _ALIGN or off + count * dt.itemsize > size:
            raise SharedError(f"shared array {key!r} lies outside the {size} bytes of {path}")
        if count == 0:
            a = np.zeros(shape, dtype=dt)
        else:
            a = np.frombuffer(mm, dtype=dt, count=count, offset=off).reshape(shape)
        out[key] = a
    return out


def _snapshot_parts(snap: WorldSnapshot) -> tuple[dict, dict]:
    """(the small parts of a snapshot, its grid-sized arrays by name)."""
    arrays = {"p_global": snap.p_global, "sensed": snap.sensed}
    arrays.update({f"p_view/{k}": v for k, v in snap.p_view.items()})
    arrays.update({f"last_ping/{k}": v for k, v in snap.last_ping.items()})
    if snap.miss is not None:
        arrays["miss"], arrays["pings"] = snap.miss, snap.pings
    if snap.last_ping_global is not None:
        arrays["last_ping_global"] = snap.last_ping_global
    small = {"iteration": snap.iteration, "vessels": {k: v.to_dict() for k, v in snap.vessels.items()},
             "active": list(snap.active), "p_view": list(snap.p_view), "last_ping": list(snap.last_ping)}
    return small, arrays


def _snapshot_from_parts(small: dict, ref: dict) -> WorldSnapshot:
    a = attach(ref, writable=True)
    try:
        return WorldSnapshot(int(small["iteration"]), a["p_global"], {k: a[f"p_view/{k}"] for k in small["p_view"]},
                             {k: a[f"last_ping/{k}"] for k in small["last_ping"]}, a["sensed"],
                             {k: VesselState.from_dict(v) for k, v in small["vessels"].items()},
                             list(small["active"]), a.get("miss"), a.get("pings"), a.get("last_ping_global"))
    except (KeyError, TypeError) as e:
        raise SharedError(f"shared snapshot {ref.get('path')}: missing {e}") from None


def _table_arrays(table: SETable) -> dict[str, np.ndarray]:
    return {k: getattr(table, k) for k in ("platform_x", "platform_y", "sonar_depths", "azimuths_deg", "ranges",
                                          "depths", "se")}


def _split_state(state: dict) -> tuple[dict, dict]:
    """(the ORG state without its big arrays, those arrays)."""
    big = {k: v for k, v in state.items() if isinstance(v, np.ndarray) and v.nbytes >= SHARE_MIN_BYTES}
    return {k: v for k, v in state.items() if k not in big}, big


def _job_dict(job: SpecJob, scenario_dict: dict) -> dict:
    return {"scenario": scenario_dict, "experiment": job.experiment.to_dict(), "steps": job.steps,
            "vessel_id": job.vessel_id, "sharing": job.sharing}


def job_to_bytes(job: SpecJob, scenario_dict: dict) -> bytes:
    """The whole job in the bytes (stdin of ``services.worker``, any host)."""
    return encode({**_job_dict(job, scenario_dict), "org_state": job.org_state, "snapshot": job.snapshot.to_dict()})


def shared_job_to_bytes(job: SpecJob, scenario_dict: dict, snapshot_ref: dict, state_ref: dict | None = None,
                        table_ref: dict | None = None) -> bytes:
    """The job with its grid-sized arrays left in shared files: the snapshot's
    (``snapshot_ref``, :class:`SharedArrays` ``put`` of its arrays), the ORG state's big
    ones (``state_ref``) and the sonar table (``table_ref``: {"ref", "source", "se_min",
    "se_max"}; None: the worker builds it)."""
    small, _ = _snapshot_parts(job.snapshot)
    state, big = _split_state(job.org_state)
    if big and state_ref is None:
        raise ValueError(f"the ORG state's arrays {sorted(big)} need a shared file")
    d = {**_job_dict(job, scenario_dict), "org_state": state if state_ref is not None else job.org_state,
         "snapshot_shared": {"small": small, "ref": snapshot_ref}}
    if state_ref is not None:
        d["org_state_shared"] = state_ref
    if table_ref is not None:
        d["table_shared"] = table_ref
    return encode(d)


def _job_from_dict(d: dict) -> tuple[SpecJob, Scenario, SETable]:
    scenario = Scenario.model_validate(d["scenario"])
    state = d["org_state"]
    if "org_state_shared" in d:
        state = {**state, **attach(d["org_state_shared"], writable=True)}
    if "snapshot_shared" in d:
        ss = d["snapshot_shared"]
        snap = _snapshot_from_parts(ss["small"], ss["ref"])
    else:
        snap = WorldSnapshot.from_dict(d["snapshot"])
    if "table_shared" in d:
        t = d["table_shared"]
        table = SETable.checked(**attach(t["ref"]), source=str(t["source"]), se_min=float(t["se_min"]),
                                se_max=float(t["se_max"]))
    else:
        table = build_sonar(scenario)
    job = SpecJob(state, snap, Experiment.from_dict(d["experiment"]), int(d["steps"]), d["vessel_id"], d["sharing"])
    return job, scenario, table


def run_job(data: bytes) -> bytes:
    """One job (either form) -> its result. The snapshot's arrays are this worker's own
    (decoded from the bytes, or a copy-on-write map), so the world writes into them."""
    c0 = time.process_time()
    job, scenario, table = _job_from_dict(decode(data))
    r = run_alternate(job, scenario, table, own=True)
    cpu = time.process_time() - c0  # the job's CPU, its decoding included (not the fork)
    return encode({"score": r.score, "knowledge": r.knowledge, "experiment": r.experiment.to_dict(),
                   "wall_s": r.wall_s, "path": [list(p) for p in r.path], "cpu_s": cpu})


def result_from_bytes(data: bytes) -> SpecResult:
    d = decode(data)
    return SpecResult(float(d["score"]), d["knowledge"], Experiment.from_dict(d["experiment"]), float(d["wall_s"]),
                      [tuple(p) for p in d["path"]], float(d.get("cpu_s", 0.0)))


#: jobs a forked worker serves before it exits, unless ``ORGSEARCH_SPEC_JOBS`` says otherwise:
#: the fork and first-run faults (~20 ms) spread over 256 jobs are < 0.1 ms each, and a
#: bounded life caps whatever a long-lived heap might gather (a worker stayed at 41 MB
#: over a 64-vessel run, docs/notes-host.md stop 24)
JOBS_PER_WORKER = 256


def jobs_per_worker(env: dict | None = None) -> int:
    """How many jobs one forked worker serves: ``ORGSEARCH_SPEC_JOBS`` if set (1: a new
    process per alternate), else :data:`JOBS_PER_WORKER`."""
    return positive_int_env("ORGSEARCH_SPEC_JOBS", JOBS_PER_WORKER, env)


def _serve(conn, jobs: int) -> None:
    """A worker's life: up to ``jobs`` jobs from the pipe, one after the other, each answered
    before the next is read; it ends after the last, at an empty message or when its parent
    closes the pipe. A job that fails ends the worker (its parent reads the closed pipe)."""
    try:
        for _ in range(jobs):
            try:
                data = conn.recv_bytes()
            except EOFError:
                return
            if not data:
                return
            conn.send_bytes(run_job(data))
    finally:
        conn.close()


class _Worker:
    __slots__ = ("proc", "conn", "left")

    def __init__(self, proc, conn, left: int):
        self.proc, self.conn, self.left = proc, conn, left

    def end(self) -> None:
        """Close its pipe (it exits at EOF) and reap it."""
        self.conn.close()
        self.proc.join(10)


class _ForkPool:
    """Workers forked from a fork server, each running a job only while this process holds
    one of the host's worker slots (:mod:`services.worker_slots`: at most N jobs on the
    host at once, N its cores). A worker that has answered waits, idle and holding no
    slot, for this process's next job until it has served ``jobs`` of them
    (:func:`jobs_per_worker`); at most N wait, as at most N run."""

    PRELOAD = ["services.worker", "services.worker_warmup"]

    def __init__(self, slots, jobs: int | None = None):
        import multiprocessing as mp
        from multiprocessing import forkserver

        server = forkserver._forkserver  # the process's one fork server
        if getattr(server, "_forkserver_pid", None) is not None and \
                list(getattr(server, "_preload_modules", self.PRELOAD)) != self.PRELOAD:
            # started for another pool of this process (world.sonar.pe's, preloading pyram
            # while the table was built): it would fork cold workers that import and warm
            # up on their own. Stopped; the first worker starts one with our preload.
            server._stop()
        self.ctx = mp.get_context("forkserver")
        self.ctx.set_forkserver_preload(self.PRELOAD)
        self.spawned = 0  # worker processes started
        self.jobs = jobs_per_worker() if jobs is None else int(jobs)
        if self.jobs < 1:
            raise ValueError(f"a worker serves at least one job, got {self.jobs}")
        self.slots = slots
        self.idle: list[_Worker] = []

    def _fork(self) -> _Worker:
        parent, child = self.ctx.Pipe()
        p = self.ctx.Process(target=_serve, args=(child, self.jobs), daemon=True)
        p.start()
        child.close()
        self.spawned += 1
        return _Worker(p, parent, self.jobs)

    def _start(self, data: bytes) -> _Worker:
        while self.idle:  # the most recently used first: its pages are warm
            w = self.idle.pop()
            if w.proc.is_alive():
                try:
                    w.conn.send_bytes(data)
                    return w
                except OSError:  # it died after its last answer: a new one takes the job
                    pass
            w.end()
        w = self._fork()
        try:
            w.conn.send_bytes(data)
        except OSError:  # the worker died at once: its finish reports it
            pass
        return w

    def _finish(self, w: _Worker) -> bytes:
        try:
            out = w.conn.recv_bytes()
        except EOFError:
            w.end()
            raise RuntimeError(f"speculation worker {w.proc.pid} died (exit code {w.proc.exitcode})") from None
        except BaseException:
            w.end()
            raise
        w.left -= 1
        if w.left > 0 and len(self.idle) < self.slots_n():
            self.idle.append(w)
        else:
            w.end()
        return out

    def slots_n(self) -> int:
        return self.slots.n if self.slots is not None else 1

    def run(self, payloads: list[bytes]) -> list[bytes]:
        # every worker is waited for before the caller drops their files
        return self.slots.run(payloads, self._start, self._finish)

    def close(self) -> None:
        """End the idle workers (running ones are always read before ``run`` returns)."""
        while self.idle:
            self.idle.pop().end()


class _Shared:
    """What a fork runner's workers read from shared files (module docstring): the table
    (once), the snapshot (kept while the speculations use the same snapshot object,
    replaced when another comes), the ORG state's big arrays (per speculation). Counts
    what it wrote and what it piped."""

    def __init__(self, table: SETable | None, tag: str, root=None):
        self.table, self.tag, self.root = table, tag, root
        self.store: SharedArrays | None = None
        self.table_ref = None
        # the snapshot whose file is kept, weakly: the agent's cache decides how long it lives
        self._snap, self._snap_ref = None, None
        self.snapshots = 0  # snapshot files written
        self.snapshot_bytes = 0
        self.alternates = 0
        self.piped_bytes = 0  # job bytes sent down the pipes

    def _open(self) -> SharedArrays:
        if self.store is None:
            self.store = SharedArrays(self.tag, self.root)
            log.info("speculation workers map shared arrays from %s", self.store.dir)
            if self.table is not None:
                t = self.table
                self.table_ref = {"ref": self.store.put("table", _table_arrays(t)), "source": str(t.source),
                                  "se_min": t.se_min, "se_max": t.se_max}
                # the process keeps one copy of the table, not two: its own SE array becomes a
                # read-only map of the file (the same values; a table is not changed once built)
                t.se = attach(self.table_ref["ref"])["se"]
        return self.store

    def payloads(self, jobs: list[SpecJob], sd: dict) -> tuple[list[bytes], list[dict]]:
        """(one job's bytes per alternate, the files to drop after this speculation)."""
        if not jobs:
            return [], []
        store = self._open()
        snaps = {id(j.snapshot): j.snapshot for j in jobs}
        kept = self._snap() if self._snap is not None else None
        if len(snaps) != 1 or jobs[0].snapshot is not kept:
            self.drop_snapshot()
            kept = None
        refs, temp = {}, []
        for k, snap in snaps.items():
            if snap is kept:
                refs[k] = self._snap_ref
                continue
            refs[k] = store.put(f"snap-{snap.iteration}", _snapshot_parts(snap)[1])
            self.snapshots += 1
            self.snapshot_bytes += refs[k]["size"]
            if len(snaps) == 1:  # kept for the next vessel's speculation on it
                self._snap, self._snap_ref = weakref.ref(snap), refs[k]
            else:
                temp.append(refs[k])
        states = {}
        for j in jobs:
            if id(j.org_state) not in states:
                big = _split_state(j.org_state)[1]
                states[id(j.org_state)] = store.put(f"org-{j.vessel_id}", big) if big else None
                if big:
                    temp.append(states[id(j.org_state)])
        out = [shared_job_to_bytes(j, sd, refs[id(j.snapshot)], states[id(j.org_state)], self.table_ref)
               for j in jobs]
        self.alternates += len(out)
        self.piped_bytes += sum(len(b) for b in out)
        return out, temp

    def drop_snapshot(self) -> None:
        if self.store is not None:
            self.store.drop(self._snap_ref)
        self._snap, self._snap_ref = None, None

    def close(self) -> None:
        self._snap, self._snap_ref = None, None
        if self.store is not None:
            self.store.close()

    def stats(self) -> dict:
        return {"alternates": self.alternates, "piped_bytes": self.piped_bytes, "snapshots_shared": self.snapshots,
                "snapshot_bytes": self.snapshot_bytes,
                "table_bytes": 0 if self.table_ref is None else self.table_ref["ref"]["size"]}


def fork_runner(scenario: Scenario, table: SETable | None = None, tag: str = "", shared: bool = True,
                root: str | Path | None = None):
    """A speculation runner (org_agent.speculation.Runner) of forked worker processes.
    ``shared``: the jobs' grid-sized arrays go through shared files (module docstring;
    ``table``: the scenario's SE table, shared too, else each worker builds it; once
    written, the table's own SE array is replaced by a read-only map of the file), not
    the pipes; ``root``: where their directory and the host's worker slots
    (:mod:`services.worker_slots`) go (default :func:`shm_root`). If the
    files cannot be written (no room, no such folder) a speculation's jobs go whole down
    the pipes, with a warning. ``run.close()`` ends the idle workers and removes the
    files (also done at exit); ``run.stats()`` counts alternates, bytes piped and
    shared, and the worker processes started."""
    pool = _ForkPool(host_slots(shm_root() if root is None else root, shm_root()))
    sd = scenario.model_dump(mode="json")
    share = _Shared(table, tag, root)

    def run(jobs: list[SpecJob]) -> list[SpecResult]:
        if not shared:
            data = [job_to_bytes(j, sd) for j in jobs]
            share.alternates += len(data)
            share.piped_bytes += sum(len(b) for b in data)
            return [result_from_bytes(b) for b in pool.run(data)]
        try:
            data, temp = share.payloads(jobs, sd)
        except (SharedError, OSError) as e:  # no room in /dev/shm: this speculation goes through the pipes
            log.warning("speculation: %s; piping the whole jobs", e)
            data, temp = [job_to_bytes(j, sd) for j in jobs], []
            share.alternates += len(data)
            share.piped_bytes += sum(len(b) for b in data)
        try:
            return [result_from_bytes(b) for b in pool.run(data)]
        finally:
            for ref in temp:
                share.store.drop(ref)

    def close() -> None:
        pool.close()
        share.close()

    run.pool = pool
    run.shared = share
    run.close = close
    run.stats = lambda: {**share.stats(), "workers_started": pool.spawned}
    return run


def spawn_runner(scenario: Scenario, cmd: list[str] | None = None):
    """A runner that starts ``python -m services.worker`` per alternate (stdin/stdout)."""
    cmd = cmd or [sys.executable, "-m", "services.worker"]
    sd = scenario.model_dump(mode="json")

    def run(jobs: list[SpecJob]) -> list[SpecResult]:
        procs = [subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE) for _ in jobs]
        out = []
        for p, j in zip(procs, jobs):
            stdout, _ = p.communicate(job_to_bytes(j, sd))
            if p.returncode != 0:
                raise RuntimeError(f"speculation worker exited with {p.returncode}")
            out.append(result_from_bytes(stdout))
        return out

    return run


def _pool_job(args):
    job, scenario_json = args  # unpickled in this worker: its arrays are its own
    scenario = Scenario.model_validate_json(scenario_json)
    return run_alternate(job, scenario, build_sonar(scenario), own=True)


def pool_runner(scenario: Scenario, pool):
    """A runner over a ``concurrent.futures.ProcessPoolExecutor`` (``run --local`` with
    ``speculation.processes``): long-lived workers, the alternates spread over them."""
    js = scenario.model_dump_json()

    def run(jobs: list[SpecJob]) -> list[SpecResult]:
        return list(pool.map(_pool_job, [(j, js) for j in jobs]))

    return run


def main(argv=None) -> int:
    """Read one job on stdin, write its result on stdout."""
    data = sys.stdin.buffer.read()
    if not data:
        print("services.worker: expected a msgpack job on stdin", file=sys.stderr)
        return 2
    sys.stdout.buffer.write(run_job(data))
    sys.stdout.buffer.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
