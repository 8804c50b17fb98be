"""Credentials and the access-control list (services.auth): written readable by their
owner only, and the ACL gives each role exactly its keys (checked against the protocol's
key functions, schemas.keys)."""

import json
import os
import stat

import pytest

from schemas import keys
from services.auth import Bundle, acl_config
from services.runs.run_folder import standard_json


def _allowed(acl: dict, role: str, flow: str, message: str) -> set[str]:
    ids = {r for p in acl["policies"] if role in p["subjects"] for r in p["rules"]}
    return {k for r in acl["rules"] if r["id"] in ids and flow in r["flows"] and message in r["messages"]
            for k in r["key_exprs"]}


def test_each_role_may_put_and_declare_only_its_own_keys():
    acl = acl_config(["r1"], ["v0", "v1"])
    assert acl["enabled"] and acl["default_permission"] == "deny"
    v0 = _allowed(acl, "agent-v0", "ingress", "put")
    assert v0 == {keys.move("r1", "v0"), keys.learned("r1", "v0"), keys.knowledge("r1", "v0"),
                  keys.rejected("r1", "v0")}
    assert _allowed(acl, "agent-v0", "ingress", "liveliness_token") == {keys.alive("r1", "v0")}
    assert _allowed(acl, "agent-v0", "ingress", "declare_queryable") == set()
    assert keys.stimuli("r1", "v1") not in _allowed(acl, "agent-v0", "egress", "put")  # no one else's stimuli
    assert _allowed(acl, "launcher", "ingress", "put") == {keys.stop("r1")}
    assert keys.stop("r1") not in _allowed(acl, "world", "ingress", "put")
    assert _allowed(acl, "world", "ingress", "declare_queryable") == {keys.snapshot("r1"), keys.scenario("r1"),
                                                                      keys.frames("r1")}
    assert keys.frame("r1") in _allowed(acl, "world", "ingress", "put")
    assert _allowed(acl, "viewer", "ingress", "put") == set() and \
        _allowed(acl, "viewer", "ingress", "declare_subscriber") == {"org/r1/**"}
    # the viewer reads: it may ask for the scenario and the frames so far, and declare or answer nothing
    assert _allowed(acl, "viewer", "ingress", "query") == {keys.scenario("r1"), keys.frames("r1")}
    for m in ("declare_queryable", "reply", "liveliness_token"):
        assert _allowed(acl, "viewer", "ingress", m) == set(), m
    with pytest.raises(ValueError, match="not a valid"):
        acl_config(["r/1"], ["v0"])


def test_the_bundle_is_written_for_its_owner_only(tmp_path):
    files = Bundle.generate(["r1"], ["v0"], tls=True).write(tmp_path / "k", listen=["tls/127.0.0.1:1"],
                                                            connect=["tls/127.0.0.1:1"])
    d = tmp_path / "k"
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    for f in d.iterdir():
        assert stat.S_IMODE(f.stat().st_mode) == 0o600, f
    assert set(files) == {"router", "world", "launcher", "viewer", "agent-v0"}
    world = json.loads(files["world"].read_text())
    assert world["transport"]["auth"]["usrpwd"]["user"] == "world"
    assert world["transport"]["link"]["tls"]["enable_mtls"] is True
    pw = dict(line.split(":", 1) for line in (d / "passwords.txt").read_text().split())
    assert len(set(pw.values())) == len(pw) == 4 and all(len(p) >= 32 for p in pw.values())
    assert not (d / "ca.key").exists()
    (tmp_path / "open").mkdir(mode=0o755)
    os.chmod(tmp_path / "open", 0o755)
    Bundle.generate(["r1"], ["v0"]).write(tmp_path / "open", ["tcp/127.0.0.1:1"], ["tcp/127.0.0.1:1"])
    assert stat.S_IMODE((tmp_path / "open").stat().st_mode) == 0o700  # tightened


def test_records_hold_standard_json_only():
    text = standard_json({"a": float("nan"), "b": [float("inf"), 1.5], "c": b"\x00\x01"})
    assert json.loads(text) == {"a": None, "b": [None, 1.5], "c": "0001"}
    assert "NaN" not in text and "Infinity" not in text


def test_an_agent_process_role_gets_exactly_its_vessels_keys(tmp_path):
    from services.auth import agent_role, pack

    assert agent_role("v0") == "agent-v0" and agent_role("v0", "v1") == "agent-v0.v1"
    acl = acl_config(["r1"], ["v0", "v1", "v2"], groups=[["v0", "v1"]])
    role = "agent-v0.v1"
    assert _allowed(acl, role, "ingress", "put") == {k for v in ("v0", "v1") for k in (
        keys.move("r1", v), keys.learned("r1", v), keys.knowledge("r1", v), keys.rejected("r1", v))}
    assert _allowed(acl, role, "ingress", "liveliness_token") == {keys.alive("r1", "v0"), keys.alive("r1", "v1")}
    assert keys.stimuli("r1", "v2") not in _allowed(acl, role, "egress", "put")
    assert keys.stimuli("r1", "v1") in _allowed(acl, role, "egress", "put")
    # the one-vessel roles stay as they were
    assert _allowed(acl, "agent-v2", "ingress", "liveliness_token") == {keys.alive("r1", "v2")}
    with pytest.raises(ValueError, match="group"):
        acl_config(["r1"], ["v0", "v1"], groups=[["v0", "v9"]])
    files = Bundle.generate(["r1"], ["v0", "v1", "v2"], groups=[["v0", "v1"], ["v2"]]).write(
        tmp_path / "k", listen=["tcp/127.0.0.1:1"], connect=["tcp/127.0.0.1:1"])
    assert set(files) == {"router", "world", "launcher", "viewer", "agent-v0", "agent-v1", "agent-v2", role}
    assert json.loads(files[role].read_text())["transport"]["auth"]["usrpwd"]["user"] == role
    manifest = json.loads((tmp_path / "k" / "bundle.json").read_text())
    assert manifest["groups"] == [["v0", "v1"]] and manifest["agents"][role] == ["v0", "v1"]
    # the launcher's packing: contiguous, sizes differing by at most one
    ids = [f"v{i}" for i in range(8)]
    assert pack(ids, 3) == [ids[0:3], ids[3:6], ids[6:8]]
    assert pack(ids, 1) == [ids] and pack(ids, None) == pack(ids, 20) == [[v] for v in ids]


def test_services_keys_writes_the_roles_of_packed_agent_processes(tmp_path, capsys):
    from services.cli import main
    from services.launcher import agent_groups

    assert main(["services", "keys", "--run", "r1", "--vessels", "v0,v1,v2,v3,v4", "--out", str(tmp_path / "k"),
                 "--agent-processes", "2"]) == 0
    names = {f.name for f in (tmp_path / "k").iterdir()}
    assert {"agent-v0.v1.v2.json5", "agent-v3.v4.json5", "agent-v0.json5", "agent-v4.json5"} <= names
    # the launcher joining with these keys runs those two processes; keys without groups: one per vessel
    assert agent_groups(["v0", "v1", "v2", "v3", "v4"], None, tmp_path / "k") == [["v0", "v1", "v2"], ["v3", "v4"]]
    assert main(["services", "keys", "--run", "r1", "--vessels", "v0,v1", "--out", str(tmp_path / "plain")]) == 0
    assert agent_groups(["v0", "v1"], None, tmp_path / "plain") == [["v0"], ["v1"]]
    assert agent_groups(["v0", "v1"], 1, tmp_path / "plain") == [["v0", "v1"]]
    assert main(["services", "keys", "--run", "r1", "--vessels", "v0,v1", "--out", str(tmp_path / "bad"),
                 "--group", "v0,v7"]) == 2


def _subject(acl: dict, sid: str) -> dict:
    return next(s for s in acl["subjects"] if s["id"] == sid)


def test_keys_for_two_hosts_link_the_routers_each_with_its_own_credentials(tmp_path, capsys):
    """``--router b=IFACE --link EP``: router-b.json5 listens where the clients connect
    and links to the main router with its own user; each side's ACL knows the other."""
    from services.cli import main

    d = tmp_path / "k"
    assert main(["services", "keys", "--run", "r1", "--vessels", "v0,v1", "--out", str(d), "--listen",
                 "tcp/127.0.0.1:7447", "--listen", "tcp/10.0.0.1:7448", "--connect", "tcp/127.0.0.1:7447",
                 "--router", "b=eth1", "--link", "tcp/10.0.0.1:7448"]) == 0
    hub, spoke = (json.loads((d / f).read_text()) for f in ("router.json5", "router-b.json5"))
    manifest = json.loads((d / "bundle.json").read_text())
    assert manifest["routers"] == ["b"] and manifest["interfaces"] == {"b": "eth1"}
    assert hub["id"] == manifest["zids"]["router"] and spoke["id"] == manifest["zids"]["router-b"] != hub["id"]
    assert hub["listen"]["endpoints"] == ["tcp/127.0.0.1:7447", "tcp/10.0.0.1:7448"] and "connect" not in hub
    assert spoke["mode"] == "router" and spoke["listen"]["endpoints"] == ["tcp/127.0.0.1:7447"]
    assert spoke["connect"]["endpoints"] == ["tcp/10.0.0.1:7448"] and spoke["connect"]["retry"]["period_max_ms"] == 500
    pw = dict(line.split(":", 1) for line in (d / "passwords.txt").read_text().split())
    usrpwd = spoke["transport"]["auth"]["usrpwd"]
    assert usrpwd["user"] == "router-b" and pw["router-b"] == usrpwd["password"]
    assert usrpwd["dictionary_file"] == hub["transport"]["auth"]["usrpwd"]["dictionary_file"]  # its own clients too
    # the main router admits the link by its user; router-b knows the main router by its id and interface
    assert _subject(hub["access_control"], "router-b") == {"id": "router-b", "usernames": ["router-b"]}
    assert _subject(spoke["access_control"], "uplink") == {"id": "uplink", "zids": [hub["id"]], "interfaces": ["eth1"]}
    for acl, sid in ((hub["access_control"], "router-b"), (spoke["access_control"], "uplink")):
        for flow in ("ingress", "egress"):
            assert _allowed(acl, sid, flow, "put") == {"org/r1/**", keys.ROUTERS_ALIVE}
            assert _allowed(acl, sid, flow, "liveliness_token") == {"org/r1/**", keys.ROUTERS_ALIVE}
    # both routers check their own clients alike; the world hears the routers' tokens
    assert _subject(spoke["access_control"], "agent-v0") == _subject(hub["access_control"], "agent-v0")
    assert keys.ROUTERS_ALIVE in _allowed(hub["access_control"], "world", "egress", "liveliness_token")
    assert keys.ROUTERS_ALIVE not in _allowed(hub["access_control"], "agent-v0", "egress", "liveliness_token")
    assert "warning" not in capsys.readouterr().err
    # with mutual TLS: each side knows the other by its certificate; the link's address is in the main one's
    assert main(["services", "keys", "--run", "r1", "--vessels", "v0", "--out", str(tmp_path / "t"), "--tls",
                 "--listen", "tls/127.0.0.1:7447", "--listen", "tls/0.0.0.0:7448", "--router", "b",
                 "--link", "tls/10.0.0.1:7448"]) == 0
    hub, spoke = (json.loads((tmp_path / "t" / f).read_text()) for f in ("router.json5", "router-b.json5"))
    assert _subject(hub["access_control"], "router-b") == {"id": "router-b", "usernames": ["router-b"],
                                                          "cert_common_names": ["router-b"]}
    assert _subject(spoke["access_control"], "uplink") == {"id": "uplink", "cert_common_names": ["router"]}
    tls = spoke["transport"]["link"]["tls"]
    assert tls["connect_certificate"].endswith("router-b.pem") and tls["listen_certificate"].endswith("router-b.pem")
    from cryptography import x509

    cert = x509.load_pem_x509_certificate((tmp_path / "t" / "router.pem").read_bytes())
    sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "10.0.0.1" in {str(a) for a in sans.get_values_for_type(x509.IPAddress)}


@pytest.mark.parametrize("args,message", [
    (["--router", "b"], "--link"),
    (["--link", "tcp/10.0.0.1:7448"], "without a router"),
    (["--router", "b", "--link", "tcp/127.0.0.1:7447"], "cannot reach 127.0.0.1"),
    (["--router", "b", "--link", "tcp/10.0.0.9:7448"], "does not listen there"),
    (["--router", "b", "--link", "tls/10.0.0.1:7448"], "does not use tcp"),
    (["--router", "b/c", "--link", "tcp/10.0.0.1:7448"], "not a valid router name"),
    (["--router", "b,b", "--link", "tcp/10.0.0.1:7448"], "repeat"),
    (["--router", "b=no/such", "--link", "tcp/10.0.0.1:7448"], "not a network interface"),
    (["--router", "b", "--link", "tcp/10.0.0.1"], "not of the form"),
])
def test_keys_across_hosts_refuse_bad_input_with_the_reason(tmp_path, capsys, args, message):
    from services.cli import main

    assert main(["services", "keys", "--run", "r1", "--vessels", "v0", "--out", str(tmp_path / "k"),
                 "--listen", "tcp/127.0.0.1:7447", "--listen", "tcp/10.0.0.1:7448", *args]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "k").exists()  # refused before anything was written


def test_keys_without_tls_or_interface_warn_that_the_main_router_is_known_by_its_id_only(tmp_path, capsys):
    from services.cli import main

    assert main(["services", "keys", "--run", "r1", "--vessels", "v0", "--out", str(tmp_path / "k"),
                 "--listen", "tcp/127.0.0.1:7447", "--listen", "tcp/10.0.0.1:7448", "--router", "b",
                 "--link", "tcp/10.0.0.1:7448"]) == 0
    assert "Zenoh id only" in capsys.readouterr().err


def test_run_remote_vessels_refuse_bad_input(tmp_path, capsys):
    from services.cli import main

    assert main(["run", "--scenario", "paper-fig15", "--out", str(tmp_path / "r"), "--remote-vessels", "v0"]) == 2
    assert "give --connect" in capsys.readouterr().err
    assert main(["run", "--scenario", "paper-fig15", "--agents", "2", "--out", str(tmp_path / "r"), "--connect",
                 "tcp/127.0.0.1:1", "--remote-vessels", "v1,v7"]) == 2
    assert "no such vessel in the run" in capsys.readouterr().err and not (tmp_path / "r").exists()
