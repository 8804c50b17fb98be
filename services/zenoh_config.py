"""The one Zenoh configuration helper of every service (the zenoh-python examples'
``common.py``): ``--mode --connect --listen --config --cfg`` plus what ZENOH.md found
necessary here.

- multicast scouting off: services only know the router they are told about;
- clients retry the router quickly (``connect/retry`` is inserted as a whole object:
  after a router restart data resumes ~10 ms after it is back) and ``open()`` waits up
  to ``connect/timeout_ms`` for a router instead of failing at once; a router linked to
  another host's router (``connect/endpoints`` in router mode) retries that link with
  the same schedule (the default took ~3 s to relink after a cut was restored), and its
  ``open()`` does not wait for it;
- a 2 s lease, so a frozen process's liveliness token goes within 2 s;
- shared memory off: every payload goes over the link, so a long-lived router keeps no
  shared-memory segments of clients that came and went (its RSS and open files stay
  flat; loopback TCP is fast enough for these payloads).
- on one host, the protocol's puts may block (:func:`put_options`, the services'
  ``--block-puts``, which the launcher sets when it starts its own router): a full send
  queue makes a put wait instead of dropping the message. Zenoh's default for a put
  drops it after 1 ms (50 ms for a message split into fragments, as a vessel's 80 kB
  stimuli are): with 64 vessels the world's burst of stimuli overran the queues toward
  the agent processes every few iterations, and each lost message held its round up by
  the world's 1 s resend (docs/notes-host.md, stop 22). A blocked put waits until there
  is room or the link closes; across a cut between hosts that back-pressure reached the
  world's own link and closed it (tests/test_services_hosts.py), so routers linked
  across hosts keep the default, and the resend recovers what is dropped.

Credentials, access control and TLS come in a configuration file (``--config``, made
by ``orgsearch services keys``); the flags are applied on top of it.

Every flag has an environment default (``ORGSEARCH_CONNECT`` etc., for compose.yaml).
"""

from __future__ import annotations

import argparse
import json
import os

__all__ = ["add_zenoh_args", "make_config", "config_from_args", "ENV_ZENOH", "put_options"]

#: environment variable -> flag
ENV_ZENOH = {"ORGSEARCH_MODE": "--mode", "ORGSEARCH_CONNECT": "--connect", "ORGSEARCH_LISTEN": "--listen",
             "ORGSEARCH_ZENOH_CONFIG": "--config"}

_RETRY = {"period_init_ms": 200, "period_max_ms": 500, "period_increase_factor": 1.5}


def _env_list(name: str) -> list[str] | None:
    v = os.environ.get(name)
    return [s.strip() for s in v.split(",") if s.strip()] if v else None


def add_zenoh_args(p: argparse.ArgumentParser, default_mode: str = "client") -> None:
    g = p.add_argument_group("zenoh")
    g.add_argument("--mode", choices=["client", "peer", "router"],
                   default=os.environ.get("ORGSEARCH_MODE", default_mode), help=f"session mode (default {default_mode})")
    g.add_argument("--connect", "-e", metavar="ENDPOINT", action="append", default=None,
                   help="router endpoint, e.g. tcp/127.0.0.1:7447 (repeatable; env ORGSEARCH_CONNECT, comma-separated)")
    g.add_argument("--listen", "-l", metavar="ENDPOINT", action="append", default=None,
                   help="endpoint to listen on (repeatable; env ORGSEARCH_LISTEN)")
    g.add_argument("--config", "-c", metavar="FILE", default=os.environ.get("ORGSEARCH_ZENOH_CONFIG"),
                   help="a Zenoh configuration file (JSON5); the flags are applied on top")
    g.add_argument("--cfg", metavar="KEY:VALUE", action="append", default=[],
                   help="any configuration key, VALUE in JSON5, e.g. --cfg 'transport/link/tx/lease:5000'")


def put_options(block: bool) -> dict:
    """Keyword arguments of a protocol message's put: blocking congestion control on one
    host (``block``), Zenoh's default (drop) otherwise (module docstring)."""
    if not block:
        return {}
    import zenoh

    return {"congestion_control": zenoh.CongestionControl.BLOCK}


def make_config(mode: str = "client", connect: list[str] | None = None, listen: list[str] | None = None,
                config_file: str | None = None, cfg: list[str] = (), lease_ms: int = 2000,
                open_timeout_ms: int = 30000):
    import zenoh

    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/link/tx/lease", json.dumps(int(lease_ms)))
    conf.insert_json5("transport/shared_memory/enabled", "false")
    conf.insert_json5("connect/retry", json.dumps(_RETRY))
    if mode != "router":
        conf.insert_json5("connect/timeout_ms", json.dumps(int(open_timeout_ms)))
    for c in cfg:
        key, sep, value = c.partition(":")
        if not sep:
            raise ValueError(f"--cfg expects KEY:VALUE, got {c!r}")
        conf.insert_json5(key, value)
    return conf


def config_from_args(args):
    connect = args.connect or _env_list("ORGSEARCH_CONNECT")
    listen = args.listen or _env_list("ORGSEARCH_LISTEN")
    return make_config(args.mode, connect, listen, args.config, args.cfg)
