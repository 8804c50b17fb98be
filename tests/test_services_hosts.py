"""Across hosts, for real on this machine: two network namespaces (hosts ``a`` and ``b``)
joined by a veth pair, addresses only on that pair and loopback, a secured router in each
(the one of ``b`` linked to the one of ``a`` over the pair, with its own credentials),
the world on ``a`` and the agents on ``b``, each service on its own host's loopback
(tests/hosts_harness.py). Skipped, with the reason, where namespaces cannot be made.

Answers are known independently: the in-process run of the same scenario and seed.

- the run over both hosts is the local run (user/password with ``orgsearch run
  --remote-vessels`` on ``a``, and mutual TLS with the services one by one);
- the link cut for 10 s mid-run and restored: the world's clock waits (the router of
  ``b`` and the vessels' tokens went with the link) and the run is the local run, every
  iteration of every vessel decided, none coasted;
- either host's router killed mid-run and started again: the local run again (the world's
  own link, or the router of ``b`` with the agents behind it);
- a cut longer than the world's ``--router-grace``: the vessels behind the lost router
  coast from then on and rejoin (with their stored ORG state) once the link is back;
- a router of ``b`` without the link's credentials is refused: nothing of ``b`` reaches
  ``a``; with them the same probes get through;
- without TLS the router of ``b`` knows the main router by its Zenoh id and the
  interface of the link: a client of ``b`` that claims that id (while the link is down)
  is still only the agent it authenticated as; by the id alone it would pass.
"""

import json
import time

import pytest

from hosts_harness import Hosts, netns_unavailable
from schemas import keys
from zenoh_harness import comparable, local_summary, scenario_file, wait_for

pytestmark = pytest.mark.service

_WHY = netns_unavailable()
if _WHY:
    pytestmark = [pytest.mark.service, pytest.mark.skip(reason=_WHY)]

VESSELS = ["v0", "v1"]
ITERATIONS = 30


@pytest.fixture
def hosts(tmp_path):
    h = Hosts(tmp_path)
    try:
        yield h
    finally:
        h.close()


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("local")
    sc, f = scenario_file(tmp, len(VESSELS), ITERATIONS)
    return sc, f, local_summary(sc, tmp / "run"), tmp / "run"


def _ports(h: Hosts) -> tuple[int, int]:
    """(the routers' loopback port, the main router's port on the pair): high, per test."""
    base = 20000 + (int(h.ns["a"].rsplit("-", 2)[1]) * 13 + int(h.ns["a"].rsplit("-", 1)[1]) * 2) % 40000
    return base, base + 1


def _keys(h: Hosts, run: str, tls: bool = False, interface: bool = True, name: str = "keys"):
    """``orgsearch services keys --router b[=IFACE] --link ...``: the main router on
    loopback and on the pair, the router of ``b`` on its loopback, linked."""
    from services.cli import main

    scheme = "tls" if tls else "tcp"
    port, link_port = _ports(h)
    local_ep, link = f"{scheme}/127.0.0.1:{port}", f"{scheme}/{h.addr['a']}:{link_port}"
    d = h.tmp / name
    router = "b" + (f"={h.veth['b']}" if interface else "")
    assert main(["services", "keys", "--run", run, "--vessels", ",".join(VESSELS), "--out", str(d),
                 "--listen", local_ep, "--listen", link, "--connect", local_ep, "--router", router, "--link", link,
                 *(["--tls"] if tls else [])]) == 0
    return d


def _fleet(h: Hosts, run: str, scenario, out, *world_args: str, tls: bool = False, launcher: bool = False):
    """Routers on both hosts, the world on ``a`` (``launcher``: started by ``orgsearch run
    --remote-vessels``, as process ``world``), the agents on ``b``, a tick probe on ``a``."""
    d = _keys(h, run, tls)
    h.service("a", "router-a", "router", "--config", str(d / "router.json5"))
    h.service("b", "router-b", "router", "--config", str(d / "router-b.json5"))
    time.sleep(1.0)
    ticks = h.probe("a", "ticks", "sub", keys.tick(run), "--config", str(d / "viewer.json5"))
    wait_for(ticks, lambda r: r.get("ready"), timeout=30)
    if launcher:
        port, _ = _ports(h)
        h.start("a", "world", ["-m", "services.cli", "run", "--scenario", str(scenario), "--out", str(out),
                               "--connect", f"tcp/127.0.0.1:{port}", "--keys", str(d), "--run-id", run,
                               "--remote-vessels", ",".join(VESSELS), "--quiet", *world_args])
    else:
        h.service("a", "world", "world", "--run", run, "--scenario", str(scenario), "--out", str(out),
                  "--no-plots", "--config", str(d / "world.json5"), *world_args)
    for v in VESSELS:
        h.service("b", f"agent-{v}", "agent", "--run", run, "--vessel", v, "--config", str(d / f"agent-{v}.json5"))
    return d, ticks


def _logged(log: str, what: str) -> float:
    """The time (epoch seconds) of the first line of a service's log containing ``what``."""
    import datetime as dt

    line = next(line for line in log.splitlines() if what in line)
    return dt.datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f").timestamp()


def _events(out):
    return [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]


def _same_run(out, local_out, summary_local):
    summary = json.loads((out / "summary.json").read_text())
    assert comparable(summary) == comparable(summary_local)
    for f in ("trajectory.jsonl", "decisions.jsonl", "rules.jsonl", "rulebase.json"):
        assert (out / f).read_text() == (local_out / f).read_text(), f
    assert summary["coasted_iterations"] == {v: [] for v in VESSELS}
    rows = [json.loads(line) for line in (out / "trajectory.jsonl").read_text().splitlines()]
    for v in VESSELS:  # every iteration of every vessel, decided by its agent
        mine = [r for r in rows if r["vessel"] == v]
        assert [r["iteration"] for r in mine] == list(range(1, ITERATIONS + 1)) and not any(r["coasted"] for r in mine)
    return summary


@pytest.mark.parametrize("tls,launcher", [(False, True), (True, False)], ids=["usrpwd-run", "mtls-services"])
def test_a_run_over_two_hosts_is_the_local_run(hosts, tmp_path, local, tls, launcher):
    sc, f, summary_local, local_out = local
    h = hosts
    # each host has loopback and its end of the pair, nothing else
    assert h.addresses("a") == sorted(["127.0.0.1/8", f"{h.addr['a']}/30"])
    assert h.addresses("b") == sorted(["127.0.0.1/8", f"{h.addr['b']}/30"])
    out = tmp_path / "run"
    _, ticks = _fleet(h, "hosts1", f, out, tls=tls, launcher=launcher)
    assert h.procs["world"].wait(timeout=90) == 0, h.log("world")[-3000:]
    summary = _same_run(out, local_out, summary_local)
    names = [e["event"] for e in _events(out)]
    assert not {"vessel_gone", "late", "router_lost", "link_lost"} & set(names), names
    starts = []
    while not ticks.empty():
        r = ticks.get()
        if r.get("phase") == "stimuli":
            starts.append(r["t"])
    per_it = sorted(b - a for a, b in zip(starts, starts[1:]))
    print(f"\nover two hosts ({'mutual TLS' if tls else 'user/password'}): {len(starts)} iterations, median "
          f"{per_it[len(per_it) // 2]:.3f} s each (from the ticks), first to last {starts[-1] - starts[0]:.1f} s; "
          f"wall_s {summary['wall_s']:.1f} s (start-up included), in-process {summary_local['wall_s']:.1f} s")
    for v in VESSELS:  # the agents left on the world's done tick
        assert h.procs[f"agent-{v}"].wait(timeout=30) == 0


def test_the_link_cut_for_10_s_loses_no_iteration(hosts, tmp_path, local):
    sc, f, summary_local, local_out = local
    h = hosts
    out = tmp_path / "run"
    cut_at = 8
    _, ticks = _fleet(h, "hosts2", f, out, "--pace", "0.2")
    seen = []
    row = wait_for(ticks, lambda r: seen.append(r) or (r.get("phase") == "stimuli" and r["iteration"] >= cut_at),
                    timeout=90)
    t_cut = time.time()
    h.link(False)
    time.sleep(10.0)
    h.link(True)
    t_back = time.time()
    assert h.procs["world"].wait(timeout=90) == 0, h.log("world")[-3000:]
    while not ticks.empty():
        seen.append(ticks.get())
    summary = _same_run(out, local_out, summary_local)
    events = _events(out)
    names = [e["event"] for e in events]
    assert not {"vessel_gone", "late", "vessel_rejoined", "link_lost"} & set(names), names
    lost = [e for e in events if e["event"] == "router_lost"]
    back = [e for e in events if e["event"] == "router_restored"]
    assert len(lost) == len(back) == 1, names
    assert cut_at <= lost[0]["iteration"] == back[0]["iteration"] <= cut_at + 1
    # the clock waited: no iteration started while the link was down, and one did soon after
    starts = [(r["t"], r["iteration"]) for r in seen if r.get("phase") == "stimuli"]
    during = [it for t, it in starts if t_cut + 0.5 < t < t_back]
    assert not during, during
    gap = max(b[0] - a[0] for a, b in zip(starts, starts[1:]))
    resumed = min(t for t, it in starts if t > t_back) - t_back
    timing = json.loads((out / "timing.json").read_text())
    t_lost, t_found = (_logged(h.log("world"), what) for what in (" lost at iteration", " back after "))
    print(f"\ncut at iteration {row['iteration']} for {t_back - t_cut:.1f} s; the world saw the router go "
          f"{t_lost - t_cut:.1f} s after the cut and come back {t_found - t_back:.2f} s after the link did; "
          f"longest gap between iterations {gap:.1f} s; next iteration {resumed:.2f} s after the link came back; "
          f"clock paused {timing['router_lost_s']:.1f} s; wall {summary['wall_s']:.1f} s")
    assert 9.5 <= gap <= 10.0 + 8.0
    assert resumed < 5.0
    assert 5.0 <= back[0]["detail"]["after_s"] <= 12.0
    assert timing["router_lost_s"] >= 5.0 and timing["link_down_s"] == 0.0


@pytest.mark.parametrize("host", ["a", "b"])
def test_a_router_killed_and_started_again_loses_no_iteration(hosts, tmp_path, local, host):
    import signal

    sc, f, summary_local, local_out = local
    h = hosts
    out = tmp_path / "run"
    d, ticks = _fleet(h, f"hosts6{host}", f, out, "--pace", "0.2")
    wait_for(ticks, lambda r: r.get("phase") == "stimuli" and r["iteration"] >= 8, timeout=90)
    name = f"router-{host}"
    h.procs[name].send_signal(signal.SIGKILL)
    h.procs[name].wait(timeout=10)
    time.sleep(2.0)
    h.service(host, f"{name}-again", "router", "--config", str(d / ("router.json5" if host == "a" else
                                                                     "router-b.json5")))
    assert h.procs["world"].wait(timeout=120) == 0, h.log("world")[-3000:]
    _same_run(out, local_out, summary_local)
    names = [e["event"] for e in _events(out)]
    assert not {"vessel_gone", "late", "vessel_rejoined"} & set(names), names
    if host == "a":  # the world's own link: its clock paused as on one host
        assert "link_lost" in names and "link_restored" in names
    else:  # the router of b, and the vessels behind it
        assert names.count("router_lost") == names.count("router_restored") == 1 and "link_lost" not in names


def test_a_cut_longer_than_the_router_grace_coasts_the_vessels_behind_it_until_they_rejoin(hosts, tmp_path):
    h = hosts
    n = 36
    sc, f = scenario_file(tmp_path, len(VESSELS), n)
    out = tmp_path / "run"
    _, ticks = _fleet(h, "hosts5", f, out, "--pace", "0.3", "--router-grace", "3")
    row = wait_for(ticks, lambda r: r.get("phase") == "stimuli" and r["iteration"] >= 6, timeout=90)
    h.link(False)
    time.sleep(10.0)
    h.link(True)
    assert h.procs["world"].wait(timeout=120) == 0, h.log("world")[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["iterations"] == n
    events = _events(out)
    names = [e["event"] for e in events]
    assert names.count("router_lost") == names.count("router_given_up") == 1, names
    lost, given_up = (next(e for e in events if e["event"] == k) for k in ("router_lost", "router_given_up"))
    assert 3.0 <= given_up["detail"]["after_s"] < 5.0
    gone = {e["vessel"]: e["iteration"] for e in events if e["event"] == "vessel_gone"}
    back = {e["vessel"]: e["iteration"] for e in events if e["event"] == "vessel_rejoined"}
    assert set(gone) == set(back) == set(VESSELS), names
    rows = [json.loads(line) for line in (out / "trajectory.jsonl").read_text().splitlines()]
    for v in VESSELS:
        coasted = summary["coasted_iterations"][v]
        # contiguous, from the step after the one it was lost in (or the next, if its move of
        # that step was in before the cut) until it answered again; none before or after
        assert coasted and coasted == list(range(coasted[0], coasted[-1] + 1))
        assert row["iteration"] <= lost["iteration"] == gone[v] and coasted[0] in (gone[v] + 1, gone[v] + 2)
        assert back[v] <= coasted[-1] <= back[v] + 1
        assert coasted[-1] < n
        mine = {r["iteration"]: r["coasted"] for r in rows if r["vessel"] == v}
        assert sorted(mine) == list(range(1, n + 1)) and [i for i in mine if mine[i]] == coasted
    print(f"\nrouter given up {given_up['detail']['after_s']} s after it went; coasted "
          f"{ {v: (c[0], c[-1]) for v, c in summary['coasted_iterations'].items()} }")


def test_a_router_without_the_links_credentials_is_refused(hosts, tmp_path):
    h = hosts
    run = "hosts3"
    d = _keys(h, run)
    good = json.loads((d / "router-b.json5").read_text())
    bad = {"no-user": dict(good["transport"]["auth"]["usrpwd"], user=None, password=None),
           "wrong-password": dict(good["transport"]["auth"]["usrpwd"], password="not-the-password")}
    h.service("a", "router-a", "router", "--config", str(d / "router.json5"))
    moves = h.probe("a", "world-probe", "sub", keys.all_vessels(run, "move"), "--config", str(d / "world.json5"))
    wait_for(moves, lambda r: r.get("ready"), timeout=30)
    for name, usrpwd in bad.items():
        conf = json.loads(json.dumps(good))
        conf["transport"]["auth"]["usrpwd"] = {k: v for k, v in usrpwd.items() if v is not None}
        (d / f"{name}.json5").write_text(json.dumps(conf))
        h.service("b", name, "router", "--config", str(d / f"{name}.json5"))
        h.probe("b", f"put-{name}", "put", keys.move(run, "v0"), "--config", str(d / "agent-v0.json5"))
        with pytest.raises(TimeoutError):
            wait_for(moves, lambda r: "key" in r, timeout=5.0)
        h.stop(f"put-{name}")
        h.stop(name)
    h.service("b", "router-b", "router", "--config", str(d / "router-b.json5"))
    h.probe("b", "put-good", "put", keys.move(run, "v0"), "--config", str(d / "agent-v0.json5"))
    got = wait_for(moves, lambda r: "key" in r, timeout=20.0)
    assert got["key"] == keys.move(run, "v0")


def test_without_tls_the_link_interface_keeps_a_client_from_posing_as_the_main_router(hosts):
    """No main router at all (the link down): a client of ``b`` with agent-v0's credentials
    and the main router's Zenoh id puts on v1's stimuli; agent-v1 on ``b`` listens."""
    from services.auth import Bundle  # noqa: F401 - the keys come from the CLI

    h = hosts
    run = "hosts4"
    got = {}
    for interface in (True, False):
        d = _keys(h, run, interface=interface, name=f"keys-{interface}")
        bundle = json.loads((d / "bundle.json").read_text())
        spoof = json.loads((d / "agent-v0.json5").read_text())
        spoof["id"] = bundle["zids"]["router"]
        (d / "spoof.json5").write_text(json.dumps(spoof))
        router = h.service("b", f"router-b-{interface}", "router", "--config", str(d / "router-b.json5"))
        time.sleep(1.0)
        stim = h.probe("b", f"v1-{interface}", "sub", keys.stimuli(run, "v1"), "--config", str(d / "agent-v1.json5"))
        wait_for(stim, lambda r: r.get("ready"), timeout=30)
        h.probe("b", f"spoof-{interface}", "put", keys.stimuli(run, "v1"), "--config", str(d / "spoof.json5"))
        try:
            wait_for(stim, lambda r: "key" in r, timeout=5.0)
            got[interface] = True
        except TimeoutError:
            got[interface] = False
        for name in (f"spoof-{interface}", f"v1-{interface}", f"router-b-{interface}"):
            h.stop(name)
        assert router.poll() is not None
    assert got == {True: False, False: True}
