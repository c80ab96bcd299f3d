"""Process entry of a node started by the supervisor: `python -m bus.run SPEC.json`.

The spec names the node's class (``"class": "module:Class"``, resolved by whoever wrote it), so a
node process looks no type name up; a spec with only a ``type`` is resolved as a graph would be.
A spec with "members" is a process of several nodes (a graph's `process:`, bus.container); "nice"
lowers the process's CPU priority (a graph's `nice:`).
"""
from __future__ import annotations

import json
import os
import signal
import sys

from .graph import load_node_class, node_class
from .node import run_spec


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def node_command(spec_path: str) -> tuple[list[str], dict]:
    """The argv and environment of a node process for a spec file (supervisor and harness alike)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    # One process a stage already uses the cores; threaded BLAS inside each only thrashes them.
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env["PYTHONPATH"] = os.pathsep.join([ROOT] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return [sys.executable, "-m", "bus.run", str(spec_path)], env


def die_with_parent(parent_pid: int | None) -> None:
    """Linux: SIGTERM this process when its parent `parent_pid` dies, even by SIGKILL (no orphans
    left running): a node under its supervisor, a take's launch under its Dask worker."""
    if not parent_pid:
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent_pid:  # it died before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    with open(argv[0]) as f:
        spec = json.load(f)
    die_with_parent(spec.get("supervisor_pid"))
    if spec.get("nice"):        # the graph's `nice:`: this process at a lower CPU priority
        os.nice(int(spec["nice"]))
    classes = {}
    for ns in spec.get("members") or [spec]:    # a process of several nodes (bus.container): each one's class
        try:
            classes[ns["id"]] = (load_node_class(ns["class"], ns.get("type", "")) if ns.get("class")
                                 else node_class(ns["type"]))
        except Exception as e:
            print(f"ERROR cannot load node type {ns.get('type')!r}: {type(e).__name__}: {e}", file=sys.stderr)
            return 2
    if spec.get("members"):
        from .container import run_container
        return run_container(spec, classes)
    return run_spec(classes[spec["id"]], spec)


if __name__ == "__main__":
    sys.exit(main())
