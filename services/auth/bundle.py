"""Credentials for a deployment or a run: a password per role (and with ``tls`` a
per-run certificate authority and a certificate per role), and the Zenoh configuration
files that use them.

    b = Bundle.generate(["r1"], ["v0", "v1"], tls=True)
    files = b.write("keys", listen=["tls/127.0.0.1:7447"], connect=["tls/127.0.0.1:7447"])
    # keys/router.json5, keys/world.json5, keys/agent-v0.json5, keys/launcher.json5, ...
    Bundle.generate(["r1"], ["v0", "v1", "v2"], groups=[["v0", "v1"]])
    # also keys/agent-v0.v1.json5: one agent process hosting v0 and v1 (their keys only)
    Bundle.generate(["r1"], ["v0", "v1"], routers=["b"], link="tcp/10.0.0.1:7448")
    # also keys/router-b.json5: the router of host b, linked to the main router at
    # tcp/10.0.0.1:7448 (one of its listen endpoints), listening where the clients connect

Everything secret is written 0600 in a folder made 0700 (refused if it exists and is
not the user's own or is open to others). Passwords come from :mod:`secrets`; the
router checks them against ``passwords.txt`` (Zenoh's ``usrpwd`` dictionary) and
applies :func:`services.auth.acl.acl_config`. ``paths_as`` writes file paths as the
processes will see them (e.g. ``/keys`` inside containers).

Across hosts (``routers``, docs/deploy.md) every router gets the same dictionary and the
same access control for its clients; the router of host ``b`` authenticates to the
main router as user ``router-b`` (and with TLS with certificate ``router-b``), and
recognises the main router by its certificate (``router``) with TLS, else by its Zenoh
id, fixed in both configurations (Zenoh's user/password check is one-way: the side that
accepts a link learns who opened it, not the other way round), and by the network
interface the link leaves by when one is given (``interfaces``): a Zenoh id is only
claimed, so without TLS or an interface a client of that router could pose as the main
router while the link is down (docs/deploy.md, measured).
"""

from __future__ import annotations

import json
import os
import secrets
import stat
from dataclasses import dataclass, field
from pathlib import Path

from services.auth.acl import acl_config, agent_roles, link_role, roles_for
from services.auth.certs import CertPair, issue, make_ca

__all__ = ["Bundle", "private_dir", "write_private", "MANIFEST"]

#: the bundle's non-secret description (runs, vessels, roles, endpoints)
MANIFEST = "bundle.json"
PASSWORDS = "passwords.txt"
#: how a linked router retries the main router (as clients retry theirs)
_RETRY = {"period_init_ms": 200, "period_max_ms": 500, "period_increase_factor": 1.5}


def _zid() -> str:
    """A random Zenoh id (hex, no leading zero: Zenoh refuses one)."""
    while True:
        z = secrets.token_hex(16)
        if z[0] != "0":
            return z


def _host(endpoint: str) -> tuple[str, str, str]:
    """(scheme, host, port) of ``tcp/HOST:PORT`` (``[v6]`` hosts unbracketed)."""
    scheme, sep, rest = endpoint.partition("/")
    addr = rest.split("#", 1)[0].split("?", 1)[0]
    host, sep2, port = addr.rpartition(":")
    if not sep or not sep2 or not host or not port.isdigit():
        raise ValueError(f"endpoint {endpoint!r} is not of the form tcp/HOST:PORT or tls/HOST:PORT")
    return scheme, host.strip("[]"), port


def _check_link(link: str, listen: list[str]) -> None:
    """The main router must listen where the other hosts' routers connect, on an address
    they can reach."""
    scheme, host, port = _host(link)
    if host in ("127.0.0.1", "localhost", "::1", "0.0.0.0", "::"):
        raise ValueError(f"--link {link}: the other hosts' routers cannot reach {host}; give the main router's "
                         f"address on their network (and --listen on it)")
    for ep in listen:
        s2, h2, p2 = _host(ep)
        if s2 == scheme and p2 == port and h2 in (host, "0.0.0.0", "::"):
            return
    raise ValueError(f"--link {link}: the main router does not listen there (its --listen: {', '.join(listen)})")


def private_dir(path) -> Path:
    """``path`` as a folder only this user can enter (made 0700, or checked)."""
    p = Path(path)
    p.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = p.lstat()
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISDIR(st.st_mode):
        raise PermissionError(f"{p} is not a plain folder")
    if st.st_uid != os.getuid():
        raise PermissionError(f"{p} belongs to another user (uid {st.st_uid}); choose a folder of your own")
    os.chmod(p, 0o700)
    return p


def write_private(path, data: bytes | str) -> Path:
    """Write ``data`` to ``path`` readable by this user only (0600; no symlink followed)."""
    p = Path(path)
    if isinstance(data, str):
        data = data.encode()
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, data)
    finally:
        os.close(fd)
    return p


@dataclass
class Bundle:
    runs: list[str]
    vessels: list[str]
    passwords: dict[str, str]
    ca: CertPair | None = None
    certs: dict[str, CertPair] = field(default_factory=dict)
    groups: list[list[str]] = field(default_factory=list)  # agent processes hosting several vessels
    routers: list[str] = field(default_factory=list)  # the routers of other hosts, linked to the main one
    link: str | None = None  # the main router's endpoint they connect to
    zids: dict[str, str] = field(default_factory=dict)  # router role -> its fixed Zenoh id (with routers)
    interfaces: dict[str, str] = field(default_factory=dict)  # router name -> interface its link leaves by

    @property
    def tls(self) -> bool:
        return self.ca is not None

    @property
    def roles(self) -> list[str]:
        return roles_for(self.vessels, self.groups)

    @property
    def link_roles(self) -> list[str]:
        return [link_role(n) for n in self.routers]

    @classmethod
    def generate(cls, runs: list[str], vessels: list[str], tls: bool = False, hosts: list[str] = (),
                 groups=(), routers=(), link: str | None = None, interfaces: dict | None = None) -> "Bundle":
        """``groups``: the vessels of each agent process that hosts several (each gets a
        role of its own, :func:`services.auth.acl.agent_role`, besides one per vessel);
        ``routers``: the names of the other hosts' routers, linked to the main router at
        ``link`` (with TLS its host is also named in the certificates); ``interfaces``:
        router name -> the network interface its link leaves by (optional)."""
        groups = [list(g) for g in groups if len(g) > 1]
        routers = list(routers)
        acl_config(runs, vessels, groups=groups, links=routers)  # validates the ids, groups and names
        if routers and not link:
            raise ValueError("the routers of other hosts need the main router's endpoint to connect to (--link)")
        if link and not routers:
            raise ValueError(f"--link {link} without a router of another host (--router NAME)")
        interfaces = dict(interfaces or {})
        for name, iface in interfaces.items():
            if name not in routers:
                raise ValueError(f"an interface for {name!r}, which is not a router of this bundle ({routers})")
            if not iface or len(iface) > 15 or any(c in iface for c in "/ \t\n:="):
                raise ValueError(f"{iface!r} is not a network interface name")
        roles = roles_for(vessels, groups)
        if len(set(vessels)) != len(vessels):
            raise ValueError(f"vessel ids repeat: {vessels}")
        links = [link_role(n) for n in routers]
        pw = {r: secrets.token_urlsafe(24) for r in [*roles, *links]}
        zids = {r: _zid() for r in ["router", *links]} if routers else {}
        kw = dict(groups=groups, routers=routers, link=link, zids=zids, interfaces=interfaces)
        if not tls:
            return cls(list(runs), list(vessels), pw, **kw)
        hosts = list(hosts)
        if link and _host(link)[1] not in hosts:
            hosts.append(_host(link)[1])  # the linked routers check the main router's name
        ca = make_ca(",".join(runs))
        certs = {r: issue(ca, r, hosts) for r in ["router", *roles, *links]}
        return cls(list(runs), list(vessels), pw, ca, certs, **kw)

    # -- configurations ----------------------------------------------------------------
    def _tls(self, role: str, where: Path, listen: bool, connect: bool | None = None) -> dict:
        """The TLS section of ``role``: its key and certificate to listen with, or to
        connect with (``connect`` defaults to ``not listen``), or both (a linked router)."""
        connect = not listen if connect is None else connect
        d = {"root_ca_certificate": str(where / "ca.pem"), "enable_mtls": True}
        if listen:
            d.update(listen_private_key=str(where / f"{role}.key"), listen_certificate=str(where / f"{role}.pem"))
        if connect:
            d.update(connect_private_key=str(where / f"{role}.key"), connect_certificate=str(where / f"{role}.pem"))
        return d

    def router_config(self, listen: list[str], where: Path) -> dict:
        """The main router (the world's host): with ``routers`` it also admits their links."""
        if self.link:
            _check_link(self.link, list(listen))
        transport = {"auth": {"usrpwd": {"dictionary_file": str(where / PASSWORDS)}},
                     "shared_memory": {"enabled": False}}
        if self.tls:
            transport["link"] = {"tls": self._tls("router", where, listen=True)}
        conf = {"mode": "router", "listen": {"endpoints": list(listen)}, "scouting": {"multicast": {"enabled": False}},
                "transport": transport,
                "access_control": acl_config(self.runs, self.vessels, tls=self.tls, groups=self.groups,
                                             links=self.routers)}
        if self.zids:
            conf["id"] = self.zids["router"]
        return conf

    def linked_router_config(self, name: str, listen: list[str], where: Path) -> dict:
        """The router of host ``name``: its own clients on ``listen`` (where every
        client configuration connects), linked to the main router at ``self.link``."""
        role = link_role(name)
        if name not in self.routers:
            raise KeyError(f"no router {name!r} in this bundle (routers: {', '.join(self.routers) or 'none'})")
        transport = {"auth": {"usrpwd": {"user": role, "password": self.passwords[role],
                                         "dictionary_file": str(where / PASSWORDS)}},
                     "shared_memory": {"enabled": False}}
        if self.tls:
            transport["link"] = {"tls": self._tls(role, where, listen=True, connect=True)}
        uplink = {"cert_common_names": ["router"]} if self.tls else {"zids": [self.zids["router"]]}
        if name in self.interfaces:
            uplink["interfaces"] = [self.interfaces[name]]
        return {"mode": "router", "id": self.zids[role], "listen": {"endpoints": list(listen)},
                "connect": {"endpoints": [self.link], "retry": dict(_RETRY)},
                "scouting": {"multicast": {"enabled": False}}, "transport": transport,
                "access_control": acl_config(self.runs, self.vessels, tls=self.tls, groups=self.groups,
                                             uplink=uplink)}

    def client_config(self, role: str, connect: list[str], where: Path) -> dict:
        if role not in self.passwords:
            raise KeyError(f"no role {role!r} in this bundle (roles: {', '.join(self.roles)})")
        transport = {"auth": {"usrpwd": {"user": role, "password": self.passwords[role]}},
                     "shared_memory": {"enabled": False}}
        if self.tls:
            transport["link"] = {"tls": self._tls(role, where, listen=False)}
        return {"mode": "client", "connect": {"endpoints": list(connect)},
                "scouting": {"multicast": {"enabled": False}}, "transport": transport}

    def write(self, out_dir, listen: list[str], connect: list[str], paths_as: str | None = None) -> dict[str, Path]:
        """Write every file; returns role -> its configuration file (``router`` too)."""
        if self.link:
            _check_link(self.link, list(listen))  # before anything is written
        out = private_dir(out_dir)
        where = Path(paths_as) if paths_as else out.resolve()
        write_private(out / PASSWORDS, "".join(f"{r}:{p}\n" for r, p in self.passwords.items()))
        if self.tls:
            write_private(out / "ca.pem", self.ca.cert_pem)
            for role, c in self.certs.items():
                write_private(out / f"{role}.pem", c.cert_pem)
                write_private(out / f"{role}.key", c.key_pem)
        files = {"router": write_private(out / "router.json5", json.dumps(self.router_config(listen, where), indent=1))}
        for name, role in zip(self.routers, self.link_roles):
            files[role] = write_private(out / f"{role}.json5",
                                        json.dumps(self.linked_router_config(name, connect, where), indent=1))
        for role in self.roles:
            files[role] = write_private(out / f"{role}.json5",
                                        json.dumps(self.client_config(role, connect, where), indent=1))
        write_private(out / MANIFEST, json.dumps({"runs": self.runs, "vessels": self.vessels, "roles": self.roles,
                                                  "groups": self.groups,
                                                  "agents": agent_roles(self.vessels, self.groups),
                                                  "tls": self.tls, "listen": list(listen),
                                                  "connect": list(connect), "routers": self.routers,
                                                  "link": self.link, "zids": self.zids,
                                                  "interfaces": self.interfaces}, indent=1))
        return files
