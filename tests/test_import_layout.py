"""The project's modules import each other without a circle, and motion's rooms only the way
motion/__init__ says (read with the standard library's ast, nothing imported)."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("motion", "msgs", "bus", "nodes", "tools", "viz", "media", "bench")
ROOM_MAY_IMPORT = {
    "curves": set(),
    "body": {"curves"},
    "capture": {"body", "curves"},
    "formats": {"body", "curves"},
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    found = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            found[_module_name(path)] = path
    return found


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The project modules `name` imports (at any depth in the file: a lazy import is still an edge)."""
    out = set()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")
                up = up[: len(up) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


def _graph():
    mods = _modules()
    known = set(mods)
    return {m: {d for d in _imports(m, p, known) if d != m.rpartition(".")[0] or not mods[d].name == "__init__.py"}
            for m, p in mods.items()}


def test_no_import_circle():
    graph = _graph()
    state, stack = {}, []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                raise AssertionError("import circle: " + " -> ".join(stack[stack.index(d):] + [d]))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_motion_rooms_import_only_what_they_may():
    graph = _graph()
    wrong = []
    for m, deps in graph.items():
        parts = m.split(".")
        if parts[0] != "motion" or len(parts) < 3:
            continue
        room = parts[1]
        for d in deps:
            dp = d.split(".")
            if dp[0] != "motion":
                wrong.append(f"{m} imports {d}: motion imports none of the project's other packages")
            elif len(dp) >= 2 and dp[1] != room and dp[1] not in ROOM_MAY_IMPORT[room]:
                wrong.append(f"{m} imports {d}: the {room} room may import only {sorted(ROOM_MAY_IMPORT[room]) or 'none'}")
    assert not wrong, "\n".join(wrong)


def test_motion_has_no_flat_modules_left():
    flat = [p.name for p in (ROOT / "motion").glob("*.py") if p.name != "__init__.py"]
    assert not flat, f"motion/ keeps its modules in rooms; flat modules left: {flat}"
