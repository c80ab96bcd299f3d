"""Batch a capture session: every take of a folder through its graph, on Dask.

    python -m tools.batch SESSION_DIR --out OUT_DIR [--set NODE.PARAM=VALUE]... [--force] [--no-compose]
                          [--scheduler tcp://HOST:8786 | --workers N [--takes-per-worker K]] [--no-progress]

A take is, directly inside SESSION_DIR (sorted by name; names starting with `.` or `_` and
`session.yaml` are left out):
- a clip file `NAME.bvh`, `NAME.csv` or `NAME.trc`: graphs/positions.yaml (source.path); a
  `NAME.truth.csv` beside it (the paper's position columns, the clip's frame and times) is its
  ground truth: the summary gives the output effectors' RMSE from it;
- a folder `NAME/` with two or more videos (.mp4 .avi .mov .mkv .m4v) and one calibration
  `calib*.yaml` (the conventions' format; import a Qualisys/Pose2Sim one with tools.calibrate
  import first): graphs/video.yaml on every video of the folder (or the take's `cameras:` in
  session.yaml, by file stem): two as left and right (with a calibration of more than two
  cameras the stems name its pair, triangulate.cameras), three or more as capture.videos, the
  stems naming the calibration's cameras.
Any other folder is an invalid take (named, with what it lacks: it fails alone); other files are
ignored and listed. `session.yaml` (optional, yaml.safe_load):

    set: [spline.cutoff_hz=4]                 # every take (a list of NODE.PARAM=VALUE or a mapping)
    takes:
      walk01: {set: [scaler.actor_head_height=1.62]}
      lab:    {cameras: [cam01, cam03]}       # these videos only (two or more)

Settings in force, later winning: the graph's, session.yaml's `set`, the command line's `--set`,
the take's own `set`.

Each take runs `python launch.py GRAPH --compose ...` (the graph is several processes: its
sources and detectors, and its stages in one, launch.py --compose, which costs less CPU for the
same files: bench/RESULTS.md "Composed offline"; `--no-compose`: a process a node) as a subprocess of
one Dask task, into OUT_DIR/.partial/, renamed to OUT_DIR/<take>/ when it is done, so a take
retried elsewhere (its worker died) never leaves half outputs. OUT_DIR/<take>/ holds the graph's
outputs, log.txt (everything the launch printed) and take.json (its record: status, exit code,
the content hash of its inputs and settings). A take whose take.json says ok with the same hash
is skipped (`--force` reruns it). OUT_DIR/summary.csv and index.html list every take.

By default a LocalCluster of one worker per core (in this process: a take is a subprocess of its
task, so a worker needs no process of its own), one thread each: one take at a time
per worker, because an offline take's stages run one after another at end of stream (about one
core busy), and a video take's two detectors already fill two (`--takes-per-worker` runs more at
once: bench/RESULTS.md "Batch: longest first"). The takes start longest first, by their estimated
work (take_cost: the videos' frames, cameras and sizes, a clip's length), so that a long take does
not start last and run alone at the end. `--scheduler` sends the takes to
an existing cluster: its workers need this project installed and see the session and OUT_DIR at
the same paths. Exit status: 0 every take ok, 1 a take failed (or was invalid), 2 a bad command
line, session or scheduler.
"""
from __future__ import annotations

import argparse
import csv
import functools
import hashlib
import html
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bus.run import die_with_parent  # noqa: E402

CLIP_SUFFIXES = (".bvh", ".csv", ".trc")
TRUTH_SUFFIX = ".truth.csv"     # NAME.truth.csv beside a clip take
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v")
SESSION_FILE = "session.yaml"
PARTIAL = ".partial"
CLIP_GRAPH, VIDEO_GRAPH = "graphs/positions.yaml", "graphs/video.yaml"
# where each graph writes its outputs (set to the take's temporary folder)
OUTPUT_PARAM = {CLIP_GRAPH: "sink.dir", VIDEO_GRAPH: "renderer.out_dir"}
RULES = ("a take is a .bvh/.csv/.trc clip, or a folder with two or more videos "
         f"({' '.join(VIDEO_SUFFIXES)}) and a calibration calib*.yaml")
SUMMARY_COLUMNS = ("take", "kind", "status", "run", "exit_code", "frames_in", "frames_out", "missing", "outlier",
                   "length", "joint_limit", "clamped", "effector_rmse_mm", "joint_rmse_deg", "time_s", "error",
                   "report", "video", "log")


class SessionError(ValueError):
    """A session that cannot be batched at all (the message names the folder or file and what is wrong)."""


@dataclass
class Take:
    name: str
    kind: str                 # clip | video | invalid
    path: Path
    inputs: list = field(default_factory=list)     # files whose content the take depends on
    graph: str = ""
    sets: list = field(default_factory=list)       # NODE.PARAM=VALUE, in order (later wins)
    error: str = ""
    hash: str = ""
    truth: Path | None = None                      # a clip take's NAME.truth.csv


# ---- the session -----------------------------------------------------------------------------
def _set_list(value, where: str) -> list[str]:
    """session.yaml's `set`: a list of NODE.PARAM=VALUE or a mapping NODE.PARAM: VALUE."""
    if value is None:
        return []
    if isinstance(value, dict):
        return [f"{k}={json.dumps(v) if isinstance(v, (list, dict)) else str(v).lower() if isinstance(v, bool) else v}"
                for k, v in value.items()]
    if isinstance(value, list) and all(isinstance(s, str) and "=" in s for s in value):
        return list(value)
    raise SessionError(f"{where}: must be a list of NODE.PARAM=VALUE or a mapping NODE.PARAM: VALUE, got {value!r}")


def read_session_file(path: Path) -> tuple[list[str], dict]:
    """(the session-wide sets, {take: {"set": [...], "cameras": [...]}}) from session.yaml."""
    if not path.exists():
        return [], {}
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise SessionError(f"{path}: cannot read ({e})") from None
    if data is None:
        return [], {}
    if not isinstance(data, dict):
        raise SessionError(f"{path}: must be a mapping with `set` and `takes`, got {type(data).__name__}")
    unknown = sorted(set(data) - {"set", "takes"})
    if unknown:
        raise SessionError(f"{path}: unknown key(s) {unknown} (known: set, takes)")
    takes = data.get("takes") or {}
    if not isinstance(takes, dict):
        raise SessionError(f"{path}: takes: must be a mapping of take name to its settings")
    per_take = {}
    for name, spec in takes.items():
        spec = spec or {}
        where = f"{path}: takes.{name}"
        if not isinstance(spec, dict) or set(spec) - {"set", "cameras"}:
            raise SessionError(f"{where}: must be a mapping with `set` and/or `cameras`, got {spec!r}")
        cams = spec.get("cameras")
        if cams is not None and not (isinstance(cams, list) and len(cams) >= 2 and len(set(cams)) == len(cams)
                                     and all(isinstance(c, str) for c in cams)):
            raise SessionError(f"{where}.cameras: must be two or more video names (file stems), got {cams!r}")
        per_take[str(name)] = {"set": _set_list(spec.get("set"), f"{where}.set"), "cameras": cams}
    return _set_list(data.get("set"), f"{path}: set"), per_take


def _video_take(folder: Path, cameras) -> Take:
    name = folder.name
    videos = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES)
    calibs = sorted(p for p in folder.iterdir() if p.is_file() and p.name.lower().startswith("calib")
                    and p.suffix.lower() in (".yaml", ".yml"))
    take = Take(name, "invalid", folder)
    if len(videos) < 2 or len(calibs) != 1:
        found = f"{len(videos)} video(s)" + (f" ({', '.join(v.name for v in videos)})" if videos else "")
        if len(calibs) > 1:
            take.error = f"{folder}: more than one calibration ({', '.join(c.name for c in calibs)}): keep one calib*.yaml"
        elif len(videos) >= 2:
            other = sorted(p.name for p in folder.iterdir() if p.is_file() and "calib" in p.name.lower())
            hint = (f"; {', '.join(other)} is not in the conventions' format: import it with "
                    "python -m tools.calibrate import ... --out calib.yaml") if other else ""
            take.error = f"{folder}: {found} but no calibration (calib.yaml){hint}"
        else:
            take.error = f"{folder}: not a take ({RULES}); it has {found}" + (
                f" and {calibs[0].name}" if calibs else " and no calibration")
        return take
    stems = {v.stem: v for v in videos}
    if cameras:
        missing = [c for c in cameras if c not in stems]
        if missing:
            take.error = f"{folder}: session.yaml cameras {missing} are not videos here (videos: {sorted(stems)})"
            return take
        chosen = [stems[c] for c in cameras]
    else:
        chosen = videos
    from motion.capture.multiview import load_camera_group

    try:
        names = [c.name for c in load_camera_group(calibs[0]).cameras]
    except (OSError, ValueError) as e:   # CalibrationError is a ValueError
        take.error = f"{calibs[0]}: cannot read the calibration ({e})"
        return take
    if len(chosen) > 2:
        # every camera: the videos named after the calibration's cameras (graphs/video.yaml's each:)
        missing = [v.stem for v in chosen if v.stem not in names]
        if missing:
            take.error = (f"{folder}: {calibs[0].name} has {len(names)} cameras ({', '.join(names)}); name the "
                          f"{len(chosen)} videos after them ({', '.join(missing)} is none), or pick two in "
                          "session.yaml (cameras:)")
            return take
        sets = [f"capture.videos=[{','.join(str(v.resolve()) for v in chosen)}]",
                f"triangulate.calibration={calibs[0].resolve()}"]
        return Take(name, "video", folder, [*chosen, calibs[0]], VIDEO_GRAPH, sets)
    left, right = chosen
    sets = [f"capture.left={left.resolve()}", f"capture.right={right.resolve()}",
            f"triangulate.calibration={calibs[0].resolve()}"]
    if len(names) > 2:
        missing = [v.stem for v in (left, right) if v.stem not in names]
        if missing:
            take.error = (f"{folder}: {calibs[0].name} has {len(names)} cameras ({', '.join(names)}); name the "
                          f"videos after two of them ({', '.join(missing)} is none)")
            return take
        sets.append(f"triangulate.cameras=[{left.stem},{right.stem}]")
    return Take(name, "video", folder, [left, right, calibs[0]], VIDEO_GRAPH, sets)


def find_takes(session: Path, extra_sets=(), exclude: Path | None = None) -> tuple[list[Take], list[str]]:
    """The session's takes (sorted by name, settings resolved) and the names of the entries ignored.

    SessionError when the folder or session.yaml cannot be used, or nothing in it is a take."""
    if not session.is_dir():
        raise SessionError(f"{session}: no such session folder")
    session_sets, per_take = read_session_file(session / SESSION_FILE)
    takes, ignored = [], []
    for p in sorted(session.iterdir()):
        if p.name.startswith((".", "_")) or p.name == SESSION_FILE or (exclude is not None and p.resolve() == exclude):
            continue
        if p.is_file() and p.name.lower().endswith(TRUTH_SUFFIX):
            continue                     # a clip take's ground truth (below)
        if p.is_file() and p.suffix.lower() in CLIP_SUFFIXES:
            truth = p.with_name(p.stem + TRUTH_SUFFIX)
            truth = truth if truth.is_file() else None
            takes.append(Take(p.stem, "clip", p, [p] + ([truth] if truth else []), CLIP_GRAPH,
                              [f"source.path={p.resolve()}"], truth=truth))
        elif p.is_dir():
            takes.append(_video_take(p, (per_take.get(p.name) or {}).get("cameras")))
        else:
            ignored.append(p.name)
    names = [t.name for t in takes]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SessionError(f"{session}: two takes would be named {dup} (e.g. walk.bvh and walk.csv): rename one")
    unknown = sorted(set(per_take) - set(names))
    if unknown:
        raise SessionError(f"{session / SESSION_FILE}: takes: {unknown} is not a take of {session} "
                           f"(takes: {', '.join(names) or 'none'})")
    if not any(t.kind != "invalid" for t in takes):
        found = "; ".join(t.error for t in takes) or f"entries: {', '.join(ignored) or 'none'}"
        raise SessionError(f"{session}: nothing a take can be made of ({RULES}); {found}")
    for t in takes:
        if t.kind != "invalid":
            t.sets += list(session_sets) + list(extra_sets) + (per_take.get(t.name) or {}).get("set", [])
    return takes, ignored


def check_settings(takes: list[Take]) -> None:
    """Each take's graph loaded with its settings (unknown node or parameter, bad value): a take
    whose settings do not fit becomes invalid, naming the problems, instead of failing in launch."""
    from bus.graph import GraphError, load_graph

    for t in takes:
        if t.kind == "invalid":
            continue
        try:
            load_graph(str(ROOT / t.graph), t.sets + [f"{OUTPUT_PARAM[t.graph]}=x"])
        except GraphError as e:
            t.kind, t.error = "invalid", f"{t.path}: settings do not fit {t.graph}: " + "; ".join(map(str, e.problems))


def content_hash(take: Take) -> str:
    """sha256 of the take's graph file, its settings and the content of its input files."""
    h = hashlib.sha256()
    h.update((ROOT / take.graph).read_bytes())
    for s in take.sets:
        h.update(b"\0set\0" + s.encode())
    for p in take.inputs:
        h.update(b"\0file\0" + Path(p).name.encode() + b"\0")
        with open(p, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


# ---- one take (runs on a Dask worker) --------------------------------------------------------
# a take's stages in one process (launch.py --compose) unless --no-compose
COMPOSE = True


def launch_argv(launch: str, graph: str, sets: list[str], compose: bool = False) -> list[str]:
    """The command that runs one take: `python launch.py GRAPH --no-progress [--compose] --set ...`
    (what bench/batch.py's sequential loop runs too, so that both give a take the same settings)."""
    argv = [sys.executable, str(launch), str(graph), "--no-progress"] + (["--compose"] if compose else [])
    for s in sets:
        argv += ["--set", s]
    return argv


def _last_error(log: Path) -> str:
    """The log's last ERROR line (else its last line), for the summary."""
    try:
        lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    errors = [ln for ln in lines if "ERROR" in ln or "Error" in ln or "error" in ln]
    return (errors or lines or [""])[-1][:300]


def truth_accuracy(effectors_csv: Path, truth_csv: str, scale: float) -> dict:
    """The take's output effectors against its NAME.truth.csv (motion.curves.tracks.effector_accuracy);
    {"truth_error": ...} naming the file when it cannot be read."""
    import numpy as np

    from motion.curves.tracks import effector_accuracy
    from motion.formats.tables import parse_positions_csv

    try:
        t, pos, valid, _ = parse_positions_csv(effectors_csv.read_text(), str(effectors_csv))
        tt, tpos, tvalid, _ = parse_positions_csv(Path(truth_csv).read_text(), str(truth_csv))
    except (OSError, ValueError) as e:
        return {"truth_error": str(e)}
    return effector_accuracy(t, np.where(valid[..., None], pos, np.nan), tt,
                             np.where(tvalid[..., None], tpos, np.nan), scale)


def run_take(spec: dict) -> dict:
    """Run one take: launch.py into a temporary folder under OUT_DIR/.partial, then rename it to
    OUT_DIR/<take>. Returns the take's record (also written as take.json)."""
    t0 = time.time()
    final = Path(spec["out"])
    tmp = final.parent / PARTIAL / f"{final.name}-{uuid.uuid4().hex[:10]}"
    tmp.mkdir(parents=True)
    argv = launch_argv(spec["launch"], spec["graph"], spec["sets"] + [f"{spec['output_param']}={tmp}"],
                       spec.get("compose", False))
    try:
        from distributed import get_worker

        worker = get_worker().name
    except (ImportError, ValueError):   # called outside a Dask worker
        worker = None
    record = {"take": spec["take"], "kind": spec["kind"], "hash": spec["hash"], "host": os.uname().nodename,
              "worker": worker,
              "command": argv}
    with open(tmp / "log.txt", "wb") as log:
        try:
            proc = subprocess.run(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                  cwd=spec["cwd"], preexec_fn=functools.partial(die_with_parent, os.getpid()),
                                  timeout=spec.get("timeout"))
            code = proc.returncode
        except subprocess.TimeoutExpired:
            code = None
    summary = {}
    if (tmp / "summary.json").exists():
        try:
            summary = json.loads((tmp / "summary.json").read_text())
        except ValueError:
            pass
    frames = summary.get("frames_out") or 0
    ok = code == 0 and frames > 0
    accuracy = dict(summary.get("accuracy") or {})
    if ok and spec.get("truth"):
        accuracy.update(truth_accuracy(tmp / "effectors.csv", spec["truth"], summary.get("scale") or 1.0))
    record.update(status="ok" if ok else "failed", exit_code=code, time_s=round(time.time() - t0, 2),
                  frames_in=summary.get("frames_in"), frames_out=frames, missing=summary.get("missing"),
                  clamped=summary.get("clamped"), **{k: (summary.get("rejected") or {}).get(k)
                                                     for k in ("outlier", "length", "joint_limit")},
                  accuracy=accuracy,
                  error="" if ok else (f"timed out after {spec.get('timeout')} s" if code is None else
                                       f"exit {code}" + ("" if code else ", no frames written") + ": "
                                       + _last_error(tmp / "log.txt")))
    (tmp / "take.json").write_text(json.dumps(record, indent=1) + "\n")
    # into place in one step (an earlier run's folder moved aside first: rename cannot replace a folder)
    old = None
    if final.exists():
        old = final.parent / PARTIAL / f"{final.name}-old-{uuid.uuid4().hex[:10]}"
        os.rename(final, old)
    os.rename(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return record


# ---- the summary ---------------------------------------------------------------------------
def _row(rec: dict, out: Path) -> dict:
    take_dir = out / rec["take"]
    acc = rec.get("accuracy") or {}

    def link(name):
        return f"{rec['take']}/{name}" if (take_dir / name).exists() else ""

    row = {k: rec.get(k, "") for k in SUMMARY_COLUMNS}
    row.update(effector_rmse_mm=acc.get("effector_rmse_mm", ""), joint_rmse_deg=acc.get("joint_rmse_deg", ""),
               report=link("report.html"), video=link("video.mp4"), log=link("log.txt"))
    if acc.get("truth_error"):
        row["error"] = f"truth: {acc['truth_error']}"
    for k in ("effector_rmse_mm", "joint_rmse_deg"):
        if isinstance(row[k], float):
            row[k] = f"{row[k]:.2f}"
    return {k: ("" if v is None else v) for k, v in row.items()}


def write_summary(records: list[dict], out: Path) -> list[dict]:
    """OUT_DIR/summary.csv and OUT_DIR/index.html, one row per take (in session order)."""
    rows = [_row(r, out) for r in records]
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=SUMMARY_COLUMNS)
        w.writeheader()
        w.writerows(rows)
    cells = []
    for r in rows:
        links = " ".join(f'<a href="{html.escape(r[k])}">{k}</a>' for k in ("report", "video", "log") if r[k])
        flags = ", ".join(f"{k} {r[k]}" for k in ("missing", "outlier", "length", "joint_limit", "clamped") if r[k])
        acc = " / ".join(f"{r[k]} {u}" for k, u in (("effector_rmse_mm", "mm"), ("joint_rmse_deg", "°")) if r[k])
        cls = "ok" if r["status"] == "ok" else "bad"
        cells.append(f'<tr class="{cls}"><td>{html.escape(r["take"])}</td><td>{r["kind"]}</td>'
                     f'<td>{r["status"]}{" (" + r["run"] + ")" if r["run"] else ""}</td><td>{r["exit_code"]}</td>'
                     f'<td>{r["frames_out"]}</td><td>{flags}</td><td>{acc}</td><td>{r["time_s"]}</td>'
                     f'<td>{links}</td><td>{html.escape(str(r["error"]))}</td></tr>')
    failed = sum(r["status"] != "ok" for r in rows)
    (out / "index.html").write_text(
        "<!doctype html><meta charset=utf-8><title>session summary</title><style>"
        "body{font-family:sans-serif}td,th{padding:2px 8px;border-bottom:1px solid #ccc}"
        ".bad td{background:#fdd}</style>"
        f"<h1>{len(rows)} take(s), {failed} failed</h1><table><tr><th>take</th><th>kind</th><th>status</th>"
        "<th>exit</th><th>frames</th><th>flags</th><th>accuracy</th><th>time (s)</th><th>outputs</th>"
        "<th>error</th></tr>\n" + "\n".join(cells) + "\n</table>\n")
    return rows


class Progress:
    """A bar over the takes on stderr (one line per finished take when stderr is not a terminal)."""

    def __init__(self, total: int, enabled: bool = True):
        self.total, self.done, self.failed, self.enabled = total, 0, 0, enabled
        self.tty = sys.stderr.isatty()

    def update(self, rec: dict) -> None:
        self.done += 1
        self.failed += rec["status"] != "ok"
        if not self.enabled:
            return
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        note = f"{rec['take']} {rec['status']}" + (f" ({rec['run']})" if rec.get("run") == "skipped" else
                                                     f" {rec['time_s']:.1f} s" if rec.get("time_s") else "")
        line = (f"[batch] [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} takes"
                f"{f', {self.failed} failed' if self.failed else ''}  {note}")
        sys.stderr.write(("\r" + line.ljust(100)) if self.tty else line + "\n")
        if self.tty and self.done == self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


# ---- the engine ----------------------------------------------------------------------------
def connect(scheduler: str | None, workers: int | None, timeout_s: float = 5.0, takes_per_worker: int = 1):
    """A dask.distributed Client: to `scheduler`, or to a new LocalCluster of `workers` workers
    (default: one per core), `takes_per_worker` threads each, in this process. SessionError naming the address when it does not answer."""
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=f"{timeout_s}s")
        except (OSError, TimeoutError, ValueError) as e:
            raise SessionError(f"--scheduler {scheduler}: the Dask scheduler does not answer ({e})") from None
    # The workers live in this process (processes=False): a take is a subprocess of its task, so a
    # worker needs no process of its own, and spawning them cost 16-38 s under load (bench/batch.py).
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=takes_per_worker, processes=False,
                           dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster)


# A take's work, seconds, roughly (only its order matters: the longest first): the launch's start,
# each camera's frames (decoded, a detector on each: MediaPipe resizes to its own input, so a
# megapixel more costs its decoding and resizing only), the offline stages' frames; a clip's
# stages per line of its file (a BVH's frames, a CSV's rows). Fitted by eye to bench/batch.py's
# take times (bench/RESULTS.md "Batch processing"): a 100-frame 1080x1920 pair ~25 s, a clip 4-10 s.
START_S, CAMERA_FRAME_S, MEGAPIXEL_FRAME_S, STAGES_FRAME_S, CLIP_LINE_S = 4.0, 0.04, 0.03, 0.05, 0.01


def _max_frames(sets) -> int:
    """capture.max_frames among a take's settings (the last wins; 0: all)."""
    n = 0
    for s in sets:
        key, _, value = s.partition("=")
        if key.strip() == "capture.max_frames":
            try:
                n = int(value)
            except ValueError:
                pass
    return n


def take_cost(take: Take) -> float:
    """A take's work, roughly (START_S ...), to start the longest first: a video take's from its
    videos' headers (frames, size; capture.max_frames), a clip's from its lines."""
    from media.recordings import VideoReader

    if take.kind != "video":
        try:
            with open(take.path, "rb") as f:
                return START_S + CLIP_LINE_S * sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b""))
        except OSError:
            return START_S
    limit, cost, longest = _max_frames(take.sets), START_S, 0
    for path in take.inputs:
        if Path(path).suffix.lower() not in VIDEO_SUFFIXES:
            continue
        try:
            v = VideoReader(str(path))
        except ValueError:
            continue            # the take will say so when it runs
        frames = v.frame_count or int(30 * 60)
        frames = min(frames, limit) if limit > 0 else frames
        cost += frames * (CAMERA_FRAME_S + MEGAPIXEL_FRAME_S * v.width * v.height / 1e6)
        longest = max(longest, frames)
        v.close()
    return cost + STAGES_FRAME_S * longest


def run_session(takes: list[Take], out: Path, client, force: bool = False, progress: bool = True, compose: bool = COMPOSE,
                timeout: float | None = None) -> list[dict]:
    """Run the session's takes on `client` (skipping the unchanged ones); the records in session order."""
    from distributed import as_completed

    out.mkdir(parents=True, exist_ok=True)
    shutil.rmtree(out / PARTIAL, ignore_errors=True)       # what an earlier, interrupted run left
    records, specs = {}, []
    bar = Progress(len(takes), progress)
    for t in takes:
        if t.kind == "invalid":
            records[t.name] = {"take": t.name, "kind": "invalid", "status": "invalid", "error": t.error}
            bar.update(records[t.name])
            continue
        t.hash = content_hash(t)
        prev = out / t.name / "take.json"
        if not force and prev.exists():
            try:
                old = json.loads(prev.read_text())
            except ValueError:
                old = {}
            if old.get("status") == "ok" and old.get("hash") == t.hash:
                records[t.name] = dict(old, run="skipped")
                bar.update(records[t.name])
                continue
        specs.append({"take": t.name, "kind": t.kind, "graph": str(ROOT / t.graph), "sets": t.sets, "hash": t.hash,
                      "truth": str(t.truth.resolve()) if t.truth else None,
                      "output_param": OUTPUT_PARAM[t.graph], "out": str((out / t.name).resolve()),
                      "launch": str(ROOT / "launch.py"), "cwd": str(ROOT), "timeout": timeout,
                      "cost": take_cost(t), "compose": compose})
    # The costliest takes first (submitted first and at a higher priority), so that a long take
    # does not start last and keep one worker busy alone at the end.
    specs.sort(key=lambda sp: -sp["cost"])
    futures = {}
    for rank, spec in enumerate(specs):
        # retries: the task raised (a file system error); a worker dying under a take is the
        # scheduler's to reschedule (distributed.scheduler.allowed-failures, 3 by default)
        fut = client.submit(run_take, spec, key=f"take-{spec['take']}-{spec['hash'][:12]}-{uuid.uuid4().hex[:6]}",
                            retries=2, pure=False, priority=len(specs) - rank)
        futures[fut] = spec["take"]
    for fut in as_completed(list(futures)):
        name = futures[fut]
        try:
            rec = dict(fut.result(), run="ran")
        except Exception as e:   # the task itself failed (not the take's graph): this take alone
            rec = {"take": name, "kind": "?", "status": "failed", "run": "ran", "error": f"{type(e).__name__}: {e}"}
        records[name] = rec
        bar.update(rec)
    shutil.rmtree(out / PARTIAL, ignore_errors=True)
    return [records[t.name] for t in takes]


class LoopbackCluster:
    """A `dask scheduler` and `dask worker` processes on loopback (one thread each, no nanny: killing
    a worker's process kills the worker), logs in `log_dir`: what tests and bench/batch.py send
    `--scheduler` to. `env`: the processes' environment (PYTHONPATH naming this project)."""

    def __init__(self, log_dir: Path, workers: int = 2, env: dict | None = None, timeout_s: float = 60.0):
        self.log_dir, self.env, self.procs, self.workers = Path(log_dir), env, [], {}
        try:
            # The scheduler binds a port of its own choosing (a port picked here and passed on
            # could be taken in between) and writes its address to the scheduler file.
            info = self.log_dir / "scheduler.json"
            self._start("scheduler", ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                      "--scheduler-file", str(info)])
            self.address = self._scheduler_address(info, timeout_s)
            for i in range(workers):
                self.workers[f"w{i}"] = self._start(f"w{i}", ["worker", self.address, "--nthreads", "1", "--no-nanny",
                                                               "--no-dashboard", "--host", "127.0.0.1", "--name", f"w{i}"])
            self._wait_for_workers(workers, timeout_s)
        except BaseException:
            self.close()
            raise

    def _start(self, name: str, args: list) -> subprocess.Popen:
        with open(self.log_dir / f"{name}.log", "wb") as log:
            p = subprocess.Popen([sys.executable, "-m", "dask", *args], cwd=ROOT, env=self.env, stdout=log,
                                 stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
        self.procs.append(p)
        return p

    def _scheduler_address(self, info: Path, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                return json.loads(info.read_text())["address"]
            except (OSError, ValueError, KeyError):   # not written yet, or half written
                if time.monotonic() > deadline or self.procs[0].poll() is not None:
                    raise RuntimeError(f"the dask scheduler did not start: {self.log_text()}") from None
                time.sleep(0.1)

    def _wait_for_workers(self, n: int, timeout_s: float) -> None:
        from distributed import Client

        deadline = time.monotonic() + timeout_s
        with Client(self.address, timeout=f"{timeout_s}s") as c:
            while len(c.scheduler_info()["workers"]) < n:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"dask workers did not register with {self.address}: {self.log_text()}")
                time.sleep(0.2)

    def log_text(self) -> str:
        return "\n".join(p.read_text(errors="replace")[-2000:] for p in sorted(self.log_dir.glob("*.log")))

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=5)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.batch", description=__doc__.split("\n\n")[0])
    ap.add_argument("session", help="the session folder (its takes: see the module's help)")
    ap.add_argument("--out", required=True, help="output folder: OUT/<take>/, summary.csv, index.html")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="a parameter for every take, as for launch.py")
    ap.add_argument("--force", action="store_true", help="rerun takes whose inputs and settings are unchanged")
    ap.add_argument("--scheduler", metavar="tcp://HOST:8786", help="an existing Dask scheduler (default: a LocalCluster)")
    ap.add_argument("--workers", type=int, help="LocalCluster workers (threads of this process, each running one take's launch.py; default: one per core)")
    ap.add_argument("--takes-per-worker", type=int, default=1, dest="takes_per_worker",
                    help="LocalCluster: takes each worker runs at once (default 1; bench/RESULTS.md \"Batch processing\")")
    ap.add_argument("--connect-timeout", type=float, default=5.0, help="seconds to reach --scheduler")
    ap.add_argument("--take-timeout", type=float, default=None, help="seconds before a take is stopped and failed")
    ap.add_argument("--compose", action=argparse.BooleanOptionalAction, default=COMPOSE,
                    help="each take's stages in one process (launch.py --compose, the default: the same outputs "
                         "for less CPU); --no-compose: a process a node")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    session, out = Path(a.session), Path(a.out)
    try:
        takes, ignored = find_takes(session, a.set, exclude=out.resolve())
        check_settings(takes)
    except SessionError as e:
        print(e, file=sys.stderr)
        return 2
    if ignored:
        print(f"[batch] ignored (not takes): {', '.join(ignored)}", file=sys.stderr)
    for t in takes:
        if t.kind == "invalid":
            print(f"[batch] invalid take {t.name}: {t.error}", file=sys.stderr)
    if a.takes_per_worker < 1:
        print(f"--takes-per-worker must be >= 1, got {a.takes_per_worker}", file=sys.stderr)
        return 2
    try:
        client = connect(a.scheduler, a.workers, a.connect_timeout, a.takes_per_worker)
    except SessionError as e:
        print(e, file=sys.stderr)
        return 2
    try:
        records = run_session(takes, out, client, force=a.force, progress=not a.no_progress, timeout=a.take_timeout,
                              compose=a.compose)
    finally:
        cluster = client.cluster
        client.close()
        if cluster is not None:
            cluster.close()
    rows = write_summary(records, out)
    bad = [r for r in rows if r["status"] != "ok"]
    for r in bad:
        print(f"[batch] {r['take']} {r['status']}: {r['error']}" + (f" (log: {out / r['log']})" if r["log"] else ""),
              file=sys.stderr)
    print(f"{len(rows)} take(s): {len(rows) - len(bad)} ok ({sum(r['run'] == 'skipped' for r in rows)} unchanged, "
          f"skipped), {len(bad)} failed; summary: {out / 'summary.csv'}, {out / 'index.html'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
