"""``orgsearch bench --system``: the whole system over Zenoh (embedded router, world
service, the agent processes, forked speculation workers) on paper-fig15 with 1, 3 and 8
vessels (``--agents K``: K only). Prints per run the wall time per iteration and the
shares of it (the world's ``timing.json``): the world's own work (sensing, stepping,
recording), the decisions (the slowest vessel's decision and learning in each round,
less the slowest speculation), messaging (each answer round's wall time less that
slowest vessel's work) and speculation (the slowest vessel's speculation time per
iteration); the messages the world sent again because no answer came within a second
(each holds its round up by that second); the total including start-up, the number of
agent processes (``--agent-processes N``, default: as many as cores) and the peak memory: the sum of
the peak resident sets (``VmHWM`` of ``/proc/PID/status``) of the long-lived processes (the
world, the agent processes and their children: the fork server and multiprocessing's
resource tracker), sampled every 0.2 s while they run; and apart, the speculation
workers (the fork servers' children, a few tens of ms each): how many were seen and the
largest VmHWM of one (most of it pages shared with its fork server, so a sum over
workers would count the same memory hundreds of times). The router lives in the bench's
own process and is not counted.

What the speculation moves: the snapshot bytes the world sent per speculation
iteration and the number of gets (the world's ``timing.json``), and from the agent
processes' logs the job bytes piped per alternate and the bytes written once into
shared files (:mod:`services.worker`)."""

from __future__ import annotations

import json
import math
import os
import re
import tempfile
import threading
import time
from pathlib import Path

__all__ = ["system_bench", "PeakRss"]


def _status(pid: int) -> dict[str, str]:
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return {}
    return dict(line.split(":", 1) for line in text.splitlines() if ":" in line)


class PeakRss:
    """Samples the peak RSS (VmHWM) of a set of processes and of their descendants in a
    thread: ``peaks`` is pid -> the largest VmHWM seen (kB); ``total_mb`` their sum."""

    def __init__(self, roots, period_s: float = 0.2):
        self.roots, self.period_s = roots, period_s  # roots: a callable -> the root pids now
        self.peaks: dict[int, int] = {}
        self.depth: dict[int, int] = {}  # 0: a root, 1: its child (fork server), 2+: a worker
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._loop, daemon=True)

    def _tree(self) -> dict[int, int]:
        parent = {}
        for d in os.listdir("/proc"):
            if d.isdigit():
                try:
                    parent[int(d)] = int(Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()[1])
                except (OSError, IndexError, ValueError):
                    pass
        pids, todo = {}, [(p, 0) for p in self.roots() if p in parent]
        while todo:
            p, d = todo.pop()
            if p not in pids:
                pids[p] = d
                todo.extend((c, d + 1) for c, pp in parent.items() if pp == p)
        return pids

    def sample(self) -> None:
        for pid, depth in self._tree().items():
            self.depth.setdefault(pid, depth)
            st = _status(pid)
            try:
                kb = int(st.get("VmHWM", "0 kB").split()[0])
            except ValueError:
                continue
            if kb > self.peaks.get(pid, 0):
                self.peaks[pid] = kb

    def _loop(self) -> None:
        while not self._stop.is_set():
            self.sample()
            self._stop.wait(self.period_s)

    def __enter__(self):
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()

    @property
    def total_mb(self) -> float:
        """The sum of the long-lived processes' peaks (depth 0 and 1), MB."""
        return sum(kb for p, kb in self.peaks.items() if self.depth.get(p, 0) <= 1) / 1024

    @property
    def long_lived(self) -> int:
        return sum(1 for p in self.peaks if self.depth.get(p, 0) <= 1)

    @property
    def workers(self) -> list[int]:
        """The peaks (kB) of the workers seen."""
        return [kb for p, kb in self.peaks.items() if self.depth.get(p, 0) >= 2]


_SPEC_LINE = re.compile(r"speculation: (\d+) snapshot get\(s\) \((\d+) served from the process's cache\), "
                        r"(\d+) alternates(?: in (\d+) worker process\(es\))?, (\d+) bytes piped \(\d+ per "
                        r"alternate\), (\d+) snapshot file\(s\) of (\d+) bytes shared, table (\d+) bytes shared")


def speculation_traffic(logs_dir: Path) -> dict:
    """The agent processes' closing ``speculation:`` lines (services.agent_service.Frame)
    summed: gets, cache hits, alternates, bytes piped, snapshot files and bytes shared,
    table bytes shared, worker processes started (0 in the lines of an older tree, which
    forked one per alternate). Zeros for logs without the line (an agent of an older tree)."""
    keys = ("gets", "hits", "alternates", "workers", "piped_bytes", "snapshot_files", "snapshot_bytes",
            "table_bytes")
    out = dict.fromkeys(keys, 0)
    for f in sorted(Path(logs_dir).glob("agent-*.log")):
        for m in _SPEC_LINE.finditer(f.read_text(errors="replace")):
            for k, v in zip(keys, m.groups()):
                out[k] += int(v or 0)
    return out


def scaled_side_km(k: int, grid: int | None = None, base_km: float = 16.0) -> float:
    """The side of the square area for ``k`` vessels: ``grid`` km when given (``--grid N``:
    N x N columns of the scenario's 1 km cells), else the paper area (16 km for up to four
    vessels) grown so that the area per vessel stays a quarter of it: 16 sqrt(k / 4) km,
    64 km for 64 vessels."""
    if grid is not None:
        if grid < 1:
            raise ValueError(f"--grid must be at least 1 column, got {grid}")
        return float(grid)
    if k < 1:
        raise ValueError(f"a fleet has at least one vessel, got {k}")
    return max(base_km, math.ceil(base_km * math.sqrt(k / 4.0)))


def scaled_scenario(scenario: str, k: int, grid: int | None = None):
    """``scenario`` (paper-fig15 by default) with ``k`` vessels on an area scaled to the
    fleet (:func:`scaled_side_km`, square, 1 km cells kept); the starts are the fleet
    defaults of :func:`world.fleet.with_vessels`."""
    from world.fleet import with_vessels
    from world.scenarios import load_scenario

    sc = load_scenario(scenario)
    side = scaled_side_km(k, grid)
    if side != sc.grid.size_m[0] / 1000.0 or side != sc.grid.size_m[1] / 1000.0:
        sc = sc.model_copy(deep=True)
        sc.grid.size_m = (side * 1000.0, side * 1000.0, sc.grid.size_m[2])
        sc = with_vessels(sc.model_copy(update={"vessels": []}), k)
        return type(sc).model_validate(sc.model_dump())
    return with_vessels(sc, k)


def system_bench(iterations: int | None = None, fleet=(1, 3, 8), scenario: str = "paper-fig15", out=print,
                 agent_processes: int | None = None, scale: bool = False, grid: int | None = None) -> dict:
    """``scale`` (``--vessels``) or ``grid``: each fleet on an area scaled to it
    (:func:`scaled_scenario`); else the scenario's own area."""
    from services.launcher import run_distributed
    from world.fleet import with_vessels
    from world.scenarios import load_scenario

    results = {}
    with tempfile.TemporaryDirectory(prefix="orgsearch-bench-") as tmp:
        for k in fleet:
            if scale or grid is not None:
                sc = scaled_scenario(scenario, k, grid)
            else:
                sc = with_vessels(load_scenario(scenario), k)
            run_dir = Path(tmp) / f"x{k}"
            procs: dict = {}
            t0 = time.perf_counter()
            with PeakRss(lambda: [p.pid for p in list(procs.values()) if p.poll() is None]) as rss:
                s = run_distributed(sc, run_dir, iterations=iterations, sharing="map", plots=False, procs_out=procs,
                                    agent_processes=agent_processes)
            total = time.perf_counter() - t0
            t = json.loads((run_dir / "timing.json").read_text())
            agents = sorted(n for n in procs if n.startswith("agent-"))
            spec = speculation_traffic(run_dir / "logs")
            due = speculation_iterations(run_dir / "speculation.jsonl")
            results[k] = {"iterations": s["iterations"], "total_s": total, "agent_processes": len(agents),
                          "peak_rss_mb": rss.total_mb, "long_lived_processes": rss.long_lived,
                          "workers_seen": len(rss.workers), "worker_peak_rss_mb": max(rss.workers, default=0) / 1024,
                          "speculation_iterations": due, "speculation": spec, **t}
            area = f"{sc.grid.size_m[0] / 1000:.0f} x {sc.grid.size_m[1] / 1000:.0f} km"
            results[k]["area_km"] = [sc.grid.size_m[0] / 1000, sc.grid.size_m[1] / 1000]
            out(f"{scenario} {k} vessel(s) on {area} in {len(agents)} agent process(es), {s['iterations']} iterations, "
                f"speculation {'on' if sc.speculation.enabled else 'off'}: "
                f"{t['per_iteration_s'] * 1e3:6.1f} ms/iteration over Zenoh, "
                f"world {_share(t, t.get('world_compute_s', 0.0))}, "
                f"decisions {_share(t, t.get('agent_compute_s', 0.0) - t.get('speculation_s', 0.0))}, "
                f"messaging {t['messaging_share']:5.1%}, speculation {t['speculation_share']:5.1%}, "
                f"messages resent {t.get('resent', 0)}, run {t['wall_s']:5.1f} s, "
                f"total with start-up {total:5.1f} s, t90 {s['t90']}, "
                f"peak RSS {rss.total_mb:5.0f} MB over {rss.long_lived} long-lived processes "
                f"(+{len(rss.workers)} workers seen, each at most {max(rss.workers, default=0) / 1024:.0f} MB)")
            if due and "snapshot_bytes" in t:
                out(f"  snapshot over Zenoh {t['snapshot_bytes'] / due / 1e6:.1f} MB per speculation iteration "
                    f"({t['snapshot_queries'] / due:.1f} gets); piped "
                    f"{spec['piped_bytes'] / max(1, spec['alternates']) / 1e3:.1f} kB per alternate "
                    f"({spec['alternates']} alternates in {spec['workers']} worker processes); shared files "
                    f"{spec['snapshot_bytes'] / due / 1e6:.1f} MB "
                    f"of snapshot per speculation iteration, tables {spec['table_bytes'] / 1e6:.0f} MB in all "
                    f"(each agent process writes its own once)")
            cpu = alternates_cpu(run_dir / "speculation.jsonl")
            results[k]["alternates_cpu_s"] = cpu
            if cpu["alternates"]:
                out(f"  speculation's own work: {cpu['alternates']} alternates, {cpu['cpu_s']:.1f} s of CPU in all "
                    f"({cpu['cpu_s'] / cpu['alternates'] * 1e3:.1f} ms each): at least "
                    f"{cpu['cpu_s'] / max(1, os.cpu_count() or 1):.1f} s of the run on {os.cpu_count()} cores")
    return results


def speculation_iterations(spec_log: Path) -> int:
    """How many iterations some vessel speculated in (speculation.jsonl)."""
    if not spec_log.exists():
        return 0
    return len({int(json.loads(line)["iteration"]) for line in spec_log.read_text().splitlines() if line.strip()})


def _share(timing: dict, seconds: float) -> str:
    """``seconds`` (summed over the run's rounds) as a share of the run's wall time."""
    wall = float(timing.get("wall_s") or 0.0)
    return f"{max(0.0, float(seconds)) / wall:5.1%}" if wall > 0 else "    -"


def alternates_cpu(spec_log: Path) -> dict:
    """The speculation alternates' CPU seconds summed over a run's speculation.jsonl (each
    alternate's job, measured in its worker): the work that no scheduling removes."""
    n, total = 0, 0.0
    if Path(spec_log).exists():
        for line in Path(spec_log).read_text().splitlines():
            cpu = json.loads(line).get("alternates_cpu_s") or []
            n += len(cpu)
            total += float(sum(cpu))
    return {"alternates": n, "cpu_s": total}
