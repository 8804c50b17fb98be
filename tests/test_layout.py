"""The house's layout: packages stand in a line and no module imports itself in a circle.

Every import counts, the ones inside functions too: a lazy import is still a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: each package may import only the ones before it
ORDER = ["schemas", "world", "org_agent", "planners", "services"]
#: what the top of services/ may hold: the Zenoh processes and what they share
# worker_slots: the speculation workers' host-wide pool, and worker_warmup: their fork
# server's warm-up, beside the worker itself
SERVICES_TOP = {"__init__", "router", "world_service", "agent_service", "worker", "worker_slots", "worker_warmup",
                "launcher", "zenoh_config", "wire", "inbound"}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in ORDER:
        for p in (ROOT / pkg).rglob("*.py"):
            parts = p.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            mods[name] = p
    return mods


def _edges(mods: dict[str, Path]) -> dict[str, set[str]]:
    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    edges = {m: set() for m in mods}
    for m, p in mods.items():
        for node in ast.walk(ast.parse(p.read_text(), str(p))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                assert node.level == 0, f"{p}: relative import"
                names = [f"{node.module}.{a.name}" for a in node.names]
            for n in names:
                r = resolve(n)
                if r is not None and r != m:
                    edges[m].add(r)
    return edges


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in edges:
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_cycle_finder_finds_a_circle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle():
    assert _cycles(_edges(_modules())) == []


def test_packages_stand_in_a_line():
    edges = _edges(_modules())
    wrong = sorted((m, d) for m, ds in edges.items() for d in ds
                   if ORDER.index(d.split(".")[0]) > ORDER.index(m.split(".")[0]))
    assert wrong == []


def _third_party(p: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(p.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module.split(".")[0])
    return out


def test_libraries_talk_no_zenoh():
    """world, org_agent and planners are plain numpy libraries; schemas encodes but never talks."""
    banned = {"schemas": {"zenoh"}, "world": {"zenoh", "msgpack"}, "org_agent": {"zenoh", "msgpack"},
              "planners": {"zenoh", "msgpack"}}
    for pkg, bad in banned.items():
        for p in (ROOT / pkg).rglob("*.py"):
            assert not _third_party(p) & bad, f"{p.relative_to(ROOT)} imports {_third_party(p) & bad}"


def test_services_top_holds_the_processes():
    top = {p.stem for p in (ROOT / "services").glob("*.py")}
    assert top <= SERVICES_TOP, sorted(top - SERVICES_TOP)


def test_every_folder_of_code_is_a_package_setuptools_finds():
    """A non-editable install (the Dockerfile's `pip install /app`) ships only what
    setuptools' find_packages finds: a folder of modules without an __init__.py (or one
    that git ignores, as `runs/` once hid services/runs/__init__.py) would be left out."""
    import subprocess

    from setuptools import find_packages

    root = Path(__file__).resolve().parents[1]
    found = set(find_packages(str(root), include=["schemas*", "world*", "org_agent*", "planners*", "services*"]))
    folders = {".".join(p.parent.relative_to(root).parts) for top in ("schemas", "world", "org_agent", "planners",
                                                                        "services")
               for p in (root / top).rglob("*.py") if "__pycache__" not in p.parts}
    assert folders - found == set()
    if (root / ".git").exists():
        inits = [str((root / pkg.replace(".", "/") / "__init__.py").relative_to(root)) for pkg in sorted(found)]
        tracked = subprocess.run(["git", "-C", str(root), "ls-files", "--", *inits], capture_output=True, text=True)
        if tracked.returncode == 0:
            assert sorted(tracked.stdout.split()) == sorted(inits)
