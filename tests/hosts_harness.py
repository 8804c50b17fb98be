"""Two hosts on this machine for the across-hosts tests: two network namespaces joined by
a veth pair, addresses only on that pair (and loopback in each), real routers and
services started inside them with ``ip netns exec``. Needs root; :func:`netns_unavailable`
says why not where it is not allowed.

Run as a script inside a namespace it is the tests' probe there (the test process
itself stays in the root namespace and reaches neither loopback):

    python tests/hosts_harness.py sub KEY --config FILE [--liveliness]   # a line per sample
    python tests/hosts_harness.py put KEY --config FILE [--every S]      # puts until killed

Everything started is stopped (SIGINT, then SIGKILL) and both namespaces are deleted
(which deletes the pair) in :meth:`Hosts.close`, also after a failure.
"""

from __future__ import annotations

import itertools
import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
_counter = itertools.count()


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=30)


def netns_unavailable() -> str | None:
    """Why two network namespaces cannot be made here (None: they can)."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2) on this machine"
    if os.geteuid() != 0:
        return "making network namespaces (`ip netns add`) needs root"
    name = f"orgprobe-{os.getpid()}"
    r = _ip("netns", "add", name, check=False)
    if r.returncode != 0:
        return f"`ip netns add` is not allowed here: {r.stderr.strip() or r.returncode}"
    _ip("netns", "del", name, check=False)
    return None


class Hosts:
    """Hosts ``a`` and ``b``: namespaces ``orgA-<pid>-<n>`` / ``orgB-<pid>-<n>`` and a veth
    pair ``oa<pid>x<n>`` / ``ob<pid>x<n>`` with 10.231.X.1/30 and 10.231.X.2/30."""

    def __init__(self, tmp: Path):
        n = next(_counter)
        pid = os.getpid()
        self.tmp = Path(tmp)
        self.ns = {"a": f"orgA-{pid}-{n}", "b": f"orgB-{pid}-{n}"}
        self.veth = {"a": f"oa{pid % 10**7}x{n}"[:15], "b": f"ob{pid % 10**7}x{n}"[:15]}
        x = (pid * 7 + n) % 250 + 1
        self.addr = {"a": f"10.231.{x}.1", "b": f"10.231.{x}.2"}
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}
        self._files = []
        self.made: list[str] = []
        (self.tmp / "logs").mkdir(parents=True, exist_ok=True)
        try:
            for h in ("a", "b"):
                _ip("netns", "add", self.ns[h])
                self.made.append(self.ns[h])
            _ip("link", "add", "name", self.veth["a"], "netns", self.ns["a"], "type", "veth", "peer", "name",
                self.veth["b"], "netns", self.ns["b"])
            for h in ("a", "b"):
                _ip("-n", self.ns[h], "link", "set", "lo", "up")
                _ip("-n", self.ns[h], "addr", "add", f"{self.addr[h]}/30", "dev", self.veth[h])
                _ip("-n", self.ns[h], "link", "set", self.veth[h], "up")
        except BaseException:
            self.close()
            raise

    # -- the link ----------------------------------------------------------------------
    def link(self, up: bool, host: str = "b") -> None:
        _ip("-n", self.ns[host], "link", "set", self.veth[host], "up" if up else "down")

    def addresses(self, host: str) -> list[str]:
        """Every IPv4 address in the namespace of ``host`` (loopback and the pair only)."""
        out = _ip("-n", self.ns[host], "-j", "addr").stdout
        return sorted(f"{a['local']}/{a['prefixlen']}" for link in json.loads(out) for a in link.get("addr_info", [])
                      if a.get("family") == "inet")

    # -- processes ---------------------------------------------------------------------
    def start(self, host: str, name: str, args: list[str], stdout_pipe: bool = False) -> subprocess.Popen:
        """``python ARGS`` in the namespace of ``host`` (this source tree on PYTHONPATH)."""
        from services.launcher import child_env

        log = self.tmp / "logs" / f"{name}.log"
        f = open(log, "a")
        self._files.append(f)
        p = subprocess.Popen(["ip", "netns", "exec", self.ns[host], sys.executable, *args], env=child_env(),
                             stdout=subprocess.PIPE if stdout_pipe else f, stderr=f if stdout_pipe else subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, text=stdout_pipe)
        self.procs[name] = p
        self.logs[name] = log
        return p

    def service(self, host: str, name: str, service: str, *args: str) -> subprocess.Popen:
        return self.start(host, name, ["-m", "services.cli", "services", service, *args])

    def probe(self, host: str, name: str, *args: str) -> queue.Queue:
        """A probe (this file as a script) whose stdout lines (JSON) arrive on the queue."""
        p = self.start(host, name, [str(HERE / "hosts_harness.py"), *args], stdout_pipe=True)
        q: queue.Queue = queue.Queue()

        def pump():
            for line in p.stdout:
                try:
                    q.put(json.loads(line))
                except ValueError:
                    pass

        threading.Thread(target=pump, daemon=True).start()
        return q

    def log(self, name: str) -> str:
        return self.logs[name].read_text()

    def stop(self, name: str, grace_s: float = 5.0) -> int | None:
        from services.launcher import stop_process

        p = self.procs[name]
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
        return stop_process(p, grace_s=grace_s)

    def close(self) -> None:
        from services.launcher import stop_process

        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.procs.values():
            stop_process(p, grace_s=3.0)
        for f in self._files:
            f.close()
        for ns in self.made:
            _ip("netns", "del", ns, check=False)
        self.made = []


# -- the probe, run inside a namespace ----------------------------------------------------
def _probe(argv: list[str]) -> int:
    import argparse

    sys.path.insert(0, str(HERE.parent))
    import zenoh

    from services.zenoh_config import make_config

    p = argparse.ArgumentParser()
    p.add_argument("what", choices=["sub", "put"])
    p.add_argument("key")
    p.add_argument("--config", required=True)
    p.add_argument("--liveliness", action="store_true")
    p.add_argument("--every", type=float, default=0.2)
    a = p.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    lock = threading.Lock()

    def emit(**row):
        with lock:
            print(json.dumps({"t": time.time(), **row}), flush=True)

    with zenoh.open(make_config("client", config_file=a.config)) as s:
        if a.what == "sub":
            def on(sample):
                data = sample.payload.to_bytes()
                row = {"key": str(sample.key_expr), "kind": str(sample.kind).rsplit(".", 1)[-1]}
                if not a.liveliness:
                    from schemas.messages import Tick, WireError, from_wire

                    try:
                        t = from_wire(Tick, data)
                        row.update(iteration=t.iteration, phase=t.phase, live=list(t.live))
                    except WireError:
                        row["bytes"] = len(data)
                emit(**row)

            if a.liveliness:
                sub = s.liveliness().declare_subscriber(a.key, on, history=True)
            else:
                sub = s.declare_subscriber(a.key, on)
            emit(ready=True)
            while not stop.wait(0.2):
                pass
            sub.undeclare()
        else:
            n = 0
            emit(ready=True)
            while not stop.wait(a.every):
                s.put(a.key, f"probe {n}")
                n += 1
    return 0


if __name__ == "__main__":
    sys.exit(_probe(sys.argv[1:]))
