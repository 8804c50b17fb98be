"""compose.yaml, offline: Debian's docker-compose accepts it, and its services, commands
and ORGSEARCH_* variables match the CLI (no Docker engine runs here)."""

import json
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "compose.yaml"


def _services() -> dict:
    """{service: {"command": [...], "environment": {...}, "image": str}} from compose.yaml,
    which keeps to block mappings with JSON flow lists (so no YAML library is needed)."""
    out, svc, block = {}, None, None
    for raw in COMPOSE.read_text().splitlines():
        line = raw.split(" #")[0].rstrip() if not raw.lstrip().startswith("#") else ""
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip())
        key, _, value = line.strip().partition(":")
        value = value.strip()
        if indent == 2:
            svc = out.setdefault(key, {"environment": {}})
        elif indent == 4 and svc is not None:
            block = key
            if value:
                svc[key] = json.loads(value) if value.startswith("[") else value.strip('"')
        elif indent == 6 and block == "environment":
            svc["environment"][key] = json.loads(value)
    return out


def test_services_and_variables_match_the_cli(monkeypatch):
    from services.cli import build_parser
    from services.cli.services import ENV
    from world.fleet import with_vessels
    from world.scenarios import load_scenario

    svcs = _services()
    assert set(svcs) == {"router", "world", "agent-0", "agent-1", "agent-2"}
    assert svcs["router"]["image"].startswith("eclipse/zenoh:")
    assert svcs["router"]["command"] == ["-c", "/keys/router.json5"]
    # published on loopback unless ORGSEARCH_BIND says otherwise
    (published,) = svcs["router"]["ports"]
    assert published.startswith("${ORGSEARCH_BIND:-127.0.0.1}:")
    port = published.rsplit(":", 1)[1]
    parsed = {}
    for name, svc in svcs.items():
        if name == "router":
            continue
        cmd = svc["command"]
        assert cmd[:2] == ["orgsearch", "services"]
        kind = cmd[2]
        for var in svc["environment"]:
            assert var in ENV, f"{name}: {var} is not read by the CLI"
            assert kind in ENV[var][0].split(), f"{name}: {var} is not an option of `services {kind}`"
        for var in ENV:
            monkeypatch.delenv(var, raising=False)
        for var, value in svc["environment"].items():
            monkeypatch.setenv(var, value)
        args = build_parser().parse_args(cmd[1:])
        assert args.service == kind
        assert svc["environment"]["ORGSEARCH_CONNECT"] == f"tcp/router:{port}"
        assert "./keys:/keys:ro" in svc["volumes"]
        parsed[name] = args
    world = parsed["world"]
    sc = with_vessels(load_scenario(world.scenario), world.agents)
    agents = {n: a for n, a in parsed.items() if n.startswith("agent-")}
    assert sorted(a.vessel for a in agents.values()) == [v.id for v in sc.vessels]
    assert {a.run for a in parsed.values()} == {"compose"}
    assert world.out.startswith("/runs/") and world.sharing in ("none", "map", "map+rules")
    # each service its own role's credentials
    assert world.config == "/keys/world.json5"
    assert {a.vessel: a.config for a in agents.values()} == {v.id: f"/keys/agent-{v.id}.json5" for v in sc.vessels}


def test_the_keys_the_compose_file_names_are_what_services_keys_writes(tmp_path):
    """The documented `orgsearch services keys` command writes every file compose.yaml
    mounts, with paths as the containers see them, and a router that listens in its
    container and admits exactly these roles."""
    from services.cli import main

    head = COMPOSE.read_text().split("services:")[0]
    cmd = " ".join(line.lstrip("# ").rstrip("\\ ") for line in head.splitlines() if "orgsearch services keys" in line
                   or line.lstrip("# ").startswith("--listen"))
    argv = cmd.split()[1:]
    argv[argv.index("--out") + 1] = str(tmp_path / "keys")
    assert main(argv) == 0
    svcs = _services()
    for svc in svcs.values():
        conf = svc["environment"].get("ORGSEARCH_ZENOH_CONFIG") or svc["command"][-1]
        f = tmp_path / "keys" / Path(conf).name
        assert f.exists() and (f.stat().st_mode & 0o777) == 0o600, f
        d = json.loads(f.read_text())
        if svc is svcs["router"]:
            assert d["listen"]["endpoints"] == ["tcp/0.0.0.0:7447"]
            assert d["transport"]["auth"]["usrpwd"]["dictionary_file"] == "/keys/passwords.txt"
            assert d["access_control"]["default_permission"] == "deny"
        else:
            assert d["connect"]["endpoints"] == [svc["environment"]["ORGSEARCH_CONNECT"]]
    assert (tmp_path / "keys").stat().st_mode & 0o777 == 0o700


@pytest.mark.skipif(shutil.which("docker-compose") is None, reason="Debian's docker-compose is not installed")
def test_docker_compose_accepts_the_file():
    r = subprocess.run(["docker-compose", "-f", str(COMPOSE), "config", "-q"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run(["docker-compose", "-f", str(COMPOSE), "config", "--services"], capture_output=True,
                       text=True, check=True)
    assert set(r.stdout.split()) == set(_services())


def test_block_puts_is_off_by_default_and_set_by_its_variable(monkeypatch):
    """`services world` and `services agent` take --block-puts, or ORGSEARCH_BLOCK_PUTS
    (1 / true / yes / on) for a one-host deployment configured by variables."""
    from services.cli import build_parser

    cmds = (["services", "world", "--run", "r", "--scenario", "paper-fig15", "--out", "o"],
            ["services", "agent", "--run", "r", "--vessel", "v0"])
    for value, want in ((None, False), ("1", True), ("TRUE", True), ("on", True), ("0", False), ("no", False)):
        if value is None:
            monkeypatch.delenv("ORGSEARCH_BLOCK_PUTS", raising=False)
        else:
            monkeypatch.setenv("ORGSEARCH_BLOCK_PUTS", value)
        for cmd in cmds:
            assert build_parser().parse_args(cmd).block_puts is want, (value, cmd[1])
    monkeypatch.delenv("ORGSEARCH_BLOCK_PUTS")
    for cmd in cmds:
        assert build_parser().parse_args([*cmd, "--block-puts"]).block_puts is True
