"""Check qadasim's import structure: layers point one way, no cycles, no private names across modules.

    python scripts/check_layers.py        # prints each violation; exit code 1 if there is any

Rules (the layers are listed in :data:`LAYERS`, lowest first):

1. a module imports only from its own layer's package or from lower layers;
2. the module-level import graph has no cycle;
3. no module imports a ``_private`` name from another module;
4. function-level imports of qadasim modules only where loading on first use is the point: the
   Mitsuba engine (``qadasim.engines.raytrace``, which ``import qadasim`` must not load), the figures
   (``qadasim.plots``: matplotlib only when a figure is drawn) and the command line (``qadasim.cli``
   imports a command's code when that command runs); rule 1 holds for them too.

``tests/test_layers.py`` runs it.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "qadasim"

#: top-level modules/packages of qadasim, lowest layer first; names on one line share a layer
LAYERS = [
    ("errors", "version", "seeds"),
    ("config",),
    ("geometry",),
    ("emission",),
    ("sensor",),
    ("channel",),
    ("engines",),
    ("signal",),
    ("estimate",),
    ("pipeline",),
    ("study", "analysis"),
    ("plots",),
    ("report",),
    ("cli",),
]
RANK = {name: i for i, names in enumerate(LAYERS) for name in names}
#: modules that may be imported inside a function, and modules that may import anything lazily
LAZY_OK = ("qadasim.engines.raytrace", "qadasim.plots")
LAZY_IMPORTERS = ("qadasim.cli",)


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def resolve(mod: str, is_pkg: bool, node: ast.ImportFrom) -> str:
    """Absolute module named by a ``from … import`` (relative levels resolved)."""
    if node.level == 0:
        return node.module or ""
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(path: Path):
    """(target module, names, lineno, at module level) for every qadasim import of a file."""
    mod = module_name(path)
    is_pkg = path.name == "__init__.py"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    top = set(map(id, tree.body))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            target = resolve(mod, is_pkg, node)
            if target == "qadasim" or target.startswith("qadasim."):
                names = [a.name for a in node.names]
                # ``from . import x`` imports the submodule x
                subs = [f"{target}.{n}" for n in names if (ROOT.parent / f"{target}.{n}".replace(".", "/")).with_suffix(".py").exists()
                        or (ROOT.parent / f"{target}.{n}".replace(".", "/") / "__init__.py").exists()]
                yield (subs[0] if subs and len(subs) == len(names) else target), names, node.lineno, id(node) in top
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name == "qadasim" or a.name.startswith("qadasim."):
                    yield a.name, [], node.lineno, id(node) in top


def layer(mod: str) -> str | None:
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else None


def check() -> list[str]:
    bad: list[str] = []
    graph: dict[str, set[str]] = {}
    files = sorted(ROOT.rglob("*.py"))
    for f in files:
        mod = module_name(f)
        me = layer(mod)
        graph.setdefault(mod, set())
        for target, names, line, toplevel in imports(f):
            where = f"{f.relative_to(ROOT.parent)}:{line}"
            them = layer(target)
            if me is not None and them is not None and me != "__main__":
                if me not in RANK or them not in RANK:
                    bad.append(f"{where}: module {mod} or {target} is missing from LAYERS")
                elif RANK[them] > RANK[me] or (RANK[them] == RANK[me] and them != me):
                    bad.append(f"{where}: {mod} (layer {me}) imports {target} (layer {them})")
            for n in names:
                if n.startswith("_") and not n.startswith("__"):
                    bad.append(f"{where}: {mod} imports the private name {n} from {target}")
            if toplevel:
                graph[mod].add(target)
            elif not (target.startswith(LAZY_OK) or mod.startswith(LAZY_IMPORTERS)):
                bad.append(f"{where}: function-level import of {target} (only {', '.join(LAZY_OK)} may be lazy, "
                           f"and anything in {', '.join(LAZY_IMPORTERS)})")
    bad += [f"import cycle: {' → '.join(c)}" for c in cycles(graph)]
    return bad


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Cycles of the module graph (a package's import of its own submodules included)."""
    def expand(t: str) -> set[str]:
        # importing a.b.c also runs a and a.b; only edges to modules we know count
        return {t} if t in graph else set()

    out, state, stack = [], {}, []

    def visit(m: str):
        state[m] = 1
        stack.append(m)
        for t in sorted(graph.get(m, ())):
            for n in expand(t):
                if state.get(n) == 1 and n != m and not m.startswith(n + "."):
                    out.append(stack[stack.index(n):] + [n])
                elif n not in state:
                    visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    return out


def main() -> int:
    bad = check()
    for b in bad:
        print(b)
    print(f"{len(bad)} violation(s)" if bad else "layers ok: one way down, no cycles, no private imports")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
