#!/usr/bin/env python3
"""The project's import graph by layer, and every import that runs up the layers.

    python scripts/import_graph.py            # the package-to-package graph and the verdict
    python scripts/import_graph.py --modules  # every module's imports of project modules
    python scripts/import_graph.py --json

Reads the source with ``ast`` (nothing is imported or run). The layers, bottom to top, are the
ones docs/architecture.md describes; a module may import its own package and the layers below its
own, never a layer above nor another package of its own layer. Exit status 1 when any import runs
up (tests/test_layering.py runs this).
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

# Where each top-level package's source lives.
ROOTS: dict[str, Path] = {
    "yor_host": REPO / "host" / "yor_host",
    "yor_lift_fw": REPO / "firmware" / "pico_lift" / "lib" / "lift",
    "hil_sim": REPO / "sim" / "hil_sim",
    "yor_client": REPO / "client" / "yor_client",
}

# (rank, layer name) per package; the longest matching prefix decides. Same rank, different
# group = not allowed to import each other (arm and nav are siblings, not a stack).
LAYERS: dict[str, tuple[int, str]] = {
    "yor_lift_fw": (0, "firmware core"),
    "yor_client": (0, "client"),  # the wire format and client: imports nothing of yor_host
    "yor_host": (0, "core"),  # yor_host/__init__.py: the version only
    "yor_host.core": (0, "core"),
    "yor_host.config": (1, "config"),
    "yor_host.kinematics": (1, "kinematics"),
    "yor_host.commands": (2, "commands"),
    "yor_host.hal": (3, "hal"),
    "yor_host.safety": (4, "safety"),
    "yor_host.arm": (5, "arm"),
    "yor_host.nav": (5, "nav"),
    "yor_host.runtime": (6, "app"),
    "yor_host.supervise": (6, "app"),
    "yor_host.doctor": (6, "app"),
    "yor_host.firmware_tools": (6, "app"),
    "yor_host.cli": (6, "app"),
    "yor_host.api": (6, "app"),
    "yor_host.camera": (6, "app"),
    "yor_host.record": (6, "app"),
    "yor_host.viewer": (6, "app"),  # --rerun: the runtime's state to a Rerun viewer
    "hil_sim": (7, "simulator"),
}


@dataclass(frozen=True)
class Edge:
    source: str  # importing module
    target: str  # imported module (project)
    line: int
    path: str


def module_name(package: str, root: Path, path: Path) -> str:
    parts = [package, *path.relative_to(root).with_suffix("").parts]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def layer_of(module: str) -> tuple[int, str] | None:
    best = ""
    for prefix in LAYERS:
        if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > len(best):
            best = prefix
    return LAYERS[best] if best else None


def edges() -> list[Edge]:
    out: list[Edge] = []
    for package, root in ROOTS.items():
        for path in sorted(root.rglob("*.py")):
            if package == "hil_sim" and "mp" in path.relative_to(root).parts:
                continue  # the simulated Pico's MicroPython modules: no project imports
            mod = module_name(package, root, path)
            tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
            for node in ast.walk(tree):
                targets: list[str] = []
                if isinstance(node, ast.ImportFrom):
                    if node.level:
                        base = mod.split(".")
                        if path.name != "__init__.py":
                            base = base[:-1]
                        base = base[: len(base) - (node.level - 1)]
                        stem = ".".join(base + ([node.module] if node.module else []))
                    else:
                        stem = node.module or ""
                    # `from pkg import submodule` imports the submodule.
                    targets = [stem]
                    for alias in node.names:
                        candidate = f"{stem}.{alias.name}"
                        if _is_module(candidate):
                            targets.append(candidate)
                elif isinstance(node, ast.Import):
                    targets = [a.name for a in node.names]
                for t in targets:
                    if t.split(".")[0] in ROOTS:
                        out.append(Edge(mod, t, node.lineno, str(path.relative_to(REPO))))
    return out


def _is_module(dotted: str) -> bool:
    package, *rest = dotted.split(".")
    root = ROOTS.get(package)
    if root is None:
        return False
    base = root.joinpath(*rest)
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def upward(all_edges: list[Edge]) -> list[tuple[Edge, str]]:
    """Edges that run up (or sideways into another group of the same rank), with why."""
    bad: list[tuple[Edge, str]] = []
    for e in all_edges:
        src, dst = layer_of(e.source), layer_of(e.target)
        if src is None or dst is None:
            bad.append((e, "a module outside the layer table"))
            continue
        if dst[0] > src[0]:
            bad.append((e, f"{src[1]} (layer {src[0]}) imports {dst[1]} (layer {dst[0]})"))
        elif dst[0] == src[0] and dst[1] != src[1]:
            bad.append((e, f"{src[1]} imports its sibling {dst[1]} (both layer {src[0]})"))
    return bad


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modules", action="store_true", help="list every module's imports")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = ap.parse_args(argv)
    all_edges = edges()
    bad = upward(all_edges)
    groups: Counter[tuple[str, str]] = Counter()
    for e in all_edges:
        s, d = layer_of(e.source), layer_of(e.target)
        if s and d and s[1] != d[1]:
            groups[(s[1], d[1])] += 1
    if args.json:
        print(json.dumps({
            "layers": {k: {"rank": v[0], "layer": v[1]} for k, v in LAYERS.items()},
            "layer_edges": [{"from": a, "to": b, "imports": n}
                            for (a, b), n in sorted(groups.items())],
            "upward": [{"from": e.source, "to": e.target, "at": f"{e.path}:{e.line}", "why": why}
                       for e, why in bad],
        }, indent=2))
        return 1 if bad else 0
    if args.modules:
        by_mod: dict[str, set[str]] = {}
        for e in all_edges:
            by_mod.setdefault(e.source, set()).add(e.target)
        for m in sorted(by_mod):
            print(f"{m} -> {', '.join(sorted(by_mod[m]))}")
        print()
    ranks = {name: rank for rank, name in LAYERS.values()}
    print("layer -> layer (imports), bottom layers last:")
    for (a, b), n in sorted(groups.items(), key=lambda kv: (-ranks[kv[0][0]], kv[0])):
        print(f"  {a:<14} -> {b:<14} {n:4d}")
    print(f"{len(bad)} upward imports")
    for e, why in bad:
        print(f"  {e.path}:{e.line}: {e.source} imports {e.target}: {why}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
