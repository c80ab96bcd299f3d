"""Where running graphs announce themselves, so a second process (tools.bag, tools.topic) finds them.

Every supervisor writes `<home>/runs/<pid>.json` while it runs: the graph, its run dir (the
per-run directory holding the ipc endpoints), the transport and keys, every node (type, pid,
running here or not) and every topic (type, publisher node, its endpoints, how many running
consumers subscribe to it in each mode). `<home>/current` names the newest one. `<home>` is
$MOCAP_HOME, by default /tmp/mocap-<uid>. Files of supervisors that died are ignored (their pid
is gone) and removed when found.
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path


def home() -> Path:
    return Path(os.environ.get("MOCAP_HOME") or f"/tmp/mocap-{os.getuid()}")


def _alive(pid) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def announce(info: dict) -> Path:
    """Write (or rewrite) this run's file and point `current` at it."""
    path = home() / "runs" / f"{info['pid']}.json"
    _write_atomic(path, json.dumps(info, indent=1))
    _write_atomic(home() / "current", str(path) + "\n")
    return path


def withdraw(pid: int) -> None:
    path = home() / "runs" / f"{pid}.json"
    try:
        path.unlink()
    except FileNotFoundError:
        pass
    cur = home() / "current"
    try:
        if cur.read_text().strip() == str(path):
            cur.unlink()
    except OSError:
        pass


def _load(path: Path) -> dict | None:
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(info, dict) or not _alive(info.get("pid")):
        if path.parent.name == "runs":
            try:
                path.unlink()
            except OSError:
                pass
        return None
    return info


def running() -> list[dict]:
    """Every live run, newest first."""
    runs = []
    for p in (home() / "runs").glob("*.json"):
        info = _load(p)
        if info is not None:
            runs.append(info)
    return sorted(runs, key=lambda i: i.get("started", 0), reverse=True)


class NoRunError(LookupError):
    pass


def find_run(which: str | None = None) -> dict:
    """A live run: `which` = a supervisor pid, a run file, or a graph path/name; None = the newest."""
    if which is None:
        try:
            cur = Path((home() / "current").read_text().strip())
            info = _load(cur)
            if info is not None:
                return info
        except OSError:
            pass
        runs = running()
        if not runs:
            raise NoRunError(f"no running graph announced in {home() / 'runs'} (start one with launch.py; "
                             f"MOCAP_HOME={os.environ.get('MOCAP_HOME', '')!s} selects another place)")
        return runs[0]
    if which.isdigit():
        info = _load(home() / "runs" / f"{which}.json")
        if info is None:
            raise NoRunError(f"no running graph with supervisor pid {which} in {home() / 'runs'}")
        return info
    if which.endswith(".json") and Path(which).exists():
        info = _load(Path(which))
        if info is None:
            raise NoRunError(f"{which}: not a live run")
        return info
    for info in running():
        if which in (info.get("graph"), info.get("name")) or Path(which).resolve() == Path(info.get("graph", "")):
            return info
    raise NoRunError(f"no running graph {which!r} (running: {[i.get('graph') for i in running()]})")
