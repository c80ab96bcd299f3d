"""bench/RESULTS.md: one section per benchmark, each rewritten by its own script, the rest kept."""
from __future__ import annotations

import os
import platform
import re
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"


def write_section(section: str, text: str, path: Path = RESULTS) -> None:
    """Replace (or append) the `## section` part of RESULTS.md with `text` (which starts with that heading).

    The file is re-read right before writing, so benchmarks run one after another keep each other's sections.
    """
    old = path.read_text() if path.exists() else "# Benchmark results\n"
    pattern = re.compile(rf"^## {re.escape(section)}[ \t]*\n.*?(?=^## |\Z)", re.S | re.M)
    block = text.rstrip("\n") + "\n\n"
    new = pattern.sub(lambda _: block, old, count=1) if pattern.search(old) else old.rstrip("\n") + "\n\n" + block
    path.write_text(new.rstrip("\n") + "\n")


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), for the machine line of each section."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine(*extras: str) -> str:
    """`nproc N, CPU, Python X` and the benchmark's own versions (extras)."""
    return ", ".join([f"nproc {os.cpu_count()}", cpu_model(), f"Python {platform.python_version()}", *extras])


def graph_params(graph: str, node_id: str, keys) -> dict:
    """`keys` of a node's params as graphs/<graph> sets them (bus.graph.load_graph, unchecked), so a
    benchmark runs with the graph's own settings rather than a copy of them."""
    from bus.graph import load_graph

    params = load_graph(Path(__file__).resolve().parents[1] / "graphs" / graph, check=False).nodes[node_id].params
    return {k: params[k] for k in keys}


def print_and_write(section: str, text: str, write: bool, path: Path = RESULTS) -> None:
    """A benchmark's section printed, and with `write` written into RESULTS.md (`write_section`)."""
    print(text)
    if write:
        write_section(section, text, path)
        print(f"wrote the {section!r} section of {path}")
