"""A Zenoh router in a Python session (``mode: router``): what ``zenohd`` is elsewhere.

    orgsearch services router --listen tcp/127.0.0.1:7447
    orgsearch services router --config keys/router-b.json5   # another host's, linked to the main one

Each router declares the liveliness token ``orgsearch/router/<zid>/alive``
(:func:`schemas.keys.router_alive`) for as long as it runs. Across hosts (one router a
host, linked, docs/deploy.md) the world sees the token of another host's router go when
the link to that host is cut, together with the tokens of the vessels behind it, and
pauses its clock instead of letting those vessels coast.
"""

from __future__ import annotations

import logging
import socket
import threading

__all__ = ["open_router", "free_port", "serve", "announce"]

log = logging.getLogger("orgsearch.router")


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def open_router(listen: list[str], config_file: str | None = None, cfg: list[str] = ()):
    import zenoh

    from services.zenoh_config import make_config

    return zenoh.open(make_config("router", listen=listen, config_file=config_file, cfg=cfg))


def announce(session):
    """Declare this router's liveliness token; keep the returned token while it runs."""
    from schemas import keys

    return session.liveliness().declare_token(keys.router_alive(session.info.zid()))


def serve(conf, stop: threading.Event | None = None) -> int:
    """Run a router until SIGINT/SIGTERM (or ``stop``)."""
    import zenoh

    stop = stop or threading.Event()
    with zenoh.open(conf) as session:
        token = announce(session)  # noqa: F841 - withdrawn when dropped
        log.info("router %s up", session.info.zid())
        try:
            while not stop.wait(0.5):
                pass
        except KeyboardInterrupt:
            log.info("router: interrupted")
        finally:
            token.undeclare()
    return 0
