"""Benchmark of the motion pipeline's throughput: the positions graph against the same functions in one process.

Input: a real clip (CMU 07_03, a walk at 120 fps) played forwards and backwards until it lasts
`--minutes` (5 by default: 36,000 frames), corrupted by motion.curves.noise (fixed seed) and written as
a positions CSV; the character fitted to the actor.

- In one process: the offline graph's stages as plain calls of the same functions with the same
  parameters (motion.curves.outliers.detect_outliers, the scaler's motion.body.actor.estimate_actor and
  motion.body.retarget onto the named character, motion.body.lengths.clamp_limb_lengths with the noise's
  tolerance, motion.curves.splines.fit_positions, motion.body.ik.solve_ik, motion.body.limits.limit_and_refit,
  FK), timed from arrays in to arrays out (`in_process`, which bench/accuracy.py uses too).
- The graph (`python launch.py graphs/positions.yaml` in a subprocess), flat out and lossless:
  timed from the source's first message to the sink's last one (both nodes log the wall time),
  with the start-up (launch to the first message: processes, imports, reading the CSV) reported
  separately. Once with 240 frames a message, once with 1; the two runs' files must be identical,
  and equal to the in-process result.
- The live graph (graphs/positions_live.yaml: one frame a message, every stage with its lag) on
  `--live-minutes` of the same input, flat out, sampling every node's RSS from /proc/PID/status
  once a second: memory must stay flat (the offline stages hold the clip by design; the live ones
  only their windows).

    python bench/throughput.py            # full run, prints the numbers
    python bench/throughput.py --write    # ... and writes the section of bench/RESULTS.md
    python bench/throughput.py --quick    # 20 s of input, no live run
"""
from __future__ import annotations

import os

# One BLAS thread per process, here and in every node (inherited): eight node processes share two
# cores, and OpenBLAS's threads then spin against each other (an eigh of 600x600, the GCV's unit
# of work, took 0.83 s with 2 threads under load against 0.13 s with 1).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime
import platform
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT, ROOT / "bench"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from accuracy import MOCAP, load_graph, with_character, write_graph  # noqa: E402
from motion.body.model import forward_kinematics  # noqa: E402
from motion.formats.bvh import clip_effector_tracks, fit_character_to_actor, parse_bvh  # noqa: E402
from motion.body.ik import solve_ik  # noqa: E402
from motion.body.lengths import clamp_limb_lengths, clamp_tolerance  # noqa: E402
from motion.curves.noise import corrupt_tracks  # noqa: E402
from motion.curves.outliers import detect_outliers  # noqa: E402
from motion.body.scaling import head_height_scale  # noqa: E402
from motion.curves.splines import fit_positions  # noqa: E402
from motion.formats.tables import format_positions_csv, parse_joints_csv, parse_positions_csv  # noqa: E402
from motion.body.limits import limit_and_refit  # noqa: E402
from bench import results  # noqa: E402

SECTION = "Motion pipeline throughput"
CLIP = "07_03"
FPS = 120.0
WALL_RE = {"first": re.compile(r"\[source\].*first message at wall time ([0-9.]+)"),
           "last": re.compile(r"\[sink\].*last message at wall time ([0-9.]+)")}



def long_input(minutes: float, work: Path, seed: int = 7):
    """A CSV of `minutes` of the clip played forwards and backwards, corrupted; and its character YAML."""
    path = MOCAP / f"{CLIP}.bvh"
    tracks = clip_effector_tracks(parse_bvh(path.read_text(), str(path)), str(path))
    character = fit_character_to_actor(tracks)
    p = tracks.positions
    cycle = np.concatenate([p, p[-2:0:-1]])     # forwards then backwards: no jump at the seams
    n = int(round(minutes * 60 * FPS))
    clean = np.tile(cycle, (int(np.ceil(n / len(cycle))), 1, 1))[:n]
    times = np.arange(n) / FPS
    noisy, valid, _ = corrupt_tracks(times, clean, seed)
    work.mkdir(parents=True, exist_ok=True)
    csv = work / f"{CLIP}_{minutes:g}min.csv"
    csv.write_text(format_positions_csv(times, np.where(valid[..., None], noisy, np.nan)))
    ch = work / "character.yaml"
    ch.write_text(yaml.safe_dump(character.to_dict(), sort_keys=False))
    return csv, ch, character


def _param(graph_params: dict, node_type: str, name: str):
    """A node's parameter as the graph gives it, else the node type's default (kept in step)."""
    from nodes import node_class

    return graph_params.get(name, node_class(node_type).params[name].default)


def in_process(times, positions, valid, character, graph: dict, exact=None, actor=None):
    """The offline graph's stages called in one process; (joints, effectors, seconds per stage).

    The same library calls with the same parameters as the nodes (nodes/scaler.py,
    nodes/length_check.py, ...). character: a motion.body.model.Character the graph's nodes are set to,
    or None for `character: auto` (the actor's body estimated from the tracks is the character).
    actor: the actor's body when known (the scaler's `actor` file), else estimated from the tracks.
    exact: optional (N, 5, 3) with NaN except for effectors to put in place of the fitted ones
    before the IK (bench/accuracy.py's angle-error budget: "what if this effector were exact").
    Returns (joints, effectors, seconds per stage, the body the IK used).
    """
    from motion.body.actor import estimate_actor
    from motion.body.retarget import noise_on_character, retarget_pose, retarget_positions

    p = {n["id"]: n.get("params", {}) for n in graph["nodes"]}
    out = {}
    t0 = time.perf_counter()
    mask = detect_outliers(times, positions, valid)
    valid = valid & ~mask
    positions = np.where(valid[..., None], positions, np.nan)   # as a message carries them (NaN = invalid)
    out["outliers"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    noise = float("nan")
    if actor is None:
        est = estimate_actor(times, positions, valid)
        actor = est.character
        noise = est.jitter_m
    if character is None:
        body = actor
    else:
        body = character
        scale = head_height_scale(character.head_height, actor.head_height)
        mode = _param(p["scaler"], "scaler", "retarget")
        noise = noise_on_character(noise, actor, character, scale, mode)
        if mode == "pose":
            positions = retarget_pose(positions, actor, character)[0]
        else:
            positions = retarget_positions(positions, actor, character, mode)[0]
    out["scaler"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    lp = p["lengths"]
    tol = clamp_tolerance(noise, *(_param(lp, "length_check", k) for k in
                                   ("noise_sigmas", "min_tolerance_m", "unknown_noise_tolerance_m")))
    positions, _, bad = clamp_limb_lengths(positions, valid, body, tol)
    valid = valid & ~bad
    out["lengths"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    fitted, ok = fit_positions(times, positions, valid, times,
                               max_gap_s=_param(p["spline"], "spline_fitter", "max_gap_s"))
    out["spline"] = time.perf_counter() - t0
    if exact is not None:
        given = np.isfinite(exact).all(axis=2)
        fitted = np.where(given[..., None], exact, fitted)
        ok = ok | given
    t0 = time.perf_counter()
    sol = solve_ik(fitted, ok, body, np.full(4, np.nan))
    out["ik"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    lim = p["limits"]
    _, _, joints, jok = limit_and_refit(times, sol.joints, sol.valid, _param(lim, "limit_filter", "preset"),
                                        _param(lim, "limit_filter", "interval_s"), times,
                                        _param(lim, "limit_filter", "max_gap_s"))
    joints = np.where(jok, joints, np.nan)
    out["limits"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    effectors = forward_kinematics(joints, body)
    out["fk"] = time.perf_counter() - t0
    return joints, effectors, out, body


class RssSampler(threading.Thread):
    """Samples VmRSS of every node process (children of `pid` running bus.run) once a period."""

    def __init__(self, pid: int, period_s: float = 1.0):
        super().__init__(daemon=True)
        self.pid, self.period = pid, period_s
        self.samples: dict[str, list[tuple[float, float]]] = {}
        self.stop = threading.Event()

    def _children(self):
        for d in os.listdir("/proc"):
            if not d.isdigit():
                continue
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
                if ppid != self.pid:
                    continue
                with open(f"/proc/{d}/cmdline", "rb") as f:
                    args = f.read().split(b"\0")
            except (OSError, ValueError, IndexError):
                continue
            if b"bus.run" in args:
                spec = Path(args[args.index(b"bus.run") + 1].decode())
                yield int(d), spec.stem

    def run(self) -> None:
        t0 = time.monotonic()
        while not self.stop.is_set():
            for pid, node in self._children():
                try:
                    with open(f"/proc/{pid}/status") as f:
                        kb = next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
                except (OSError, StopIteration):
                    continue
                self.samples.setdefault(node, []).append((time.monotonic() - t0, kb / 1024.0))
            self.stop.wait(self.period)


def run_graph(graph_path: Path, source: Path, out: Path, sample_rss: bool = False) -> dict:
    """Launch a graph and time it from the first message to the last (and its start-up)."""
    cmd = [sys.executable, str(ROOT / "launch.py"), str(graph_path), "--set", f"source.path={source}",
           "--set", f"sink.dir={out}", "--no-progress"]
    started = time.time()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sampler = RssSampler(proc.pid) if sample_rss else None
    if sampler:
        sampler.start()
    stdout, stderr = proc.communicate(timeout=7200)
    ended = time.time()
    if sampler:
        sampler.stop.set()
        sampler.join()
    if proc.returncode != 0:
        raise RuntimeError(f"{graph_path}: launch.py exited {proc.returncode}:\n{stderr[-3000:]}")
    walls = {}
    for k, rx in WALL_RE.items():
        m = rx.search(stderr)
        if not m:
            raise RuntimeError(f"{graph_path}: no '{k} message at wall time' line in the log")
        walls[k] = float(m.group(1))
    return {"startup_s": walls["first"] - started, "pipeline_s": walls["last"] - walls["first"],
            "total_s": ended - started, "rss": sampler.samples if sampler else {}}


def rss_summary(samples: dict) -> dict:
    """Per node: RSS (MB) after the first tenth of the run, at the middle, at the end; growth."""
    out = {}
    for node, s in sorted(samples.items()):
        if len(s) < 5:
            continue
        mb = np.array([v for _, v in s])
        k = len(mb)
        early, mid, late = mb[k // 10], mb[k // 2], mb[-1]
        out[node] = {"early": early, "mid": mid, "end": late, "max": mb.max(), "growth": late - early}
    return out


def files_identical(a: Path, b: Path) -> bool:
    return all((a / f).read_bytes() == (b / f).read_bytes()
               for f in ("joints.csv", "effectors.csv", "flags.csv", "summary.json"))


def _spread(values) -> str:
    return "runs " + ", ".join(f"{v:.1f}" for v in values)


def format_section(r: dict) -> str:
    n, dur = r["frames"], r["frames"] / FPS
    lines = [f"## {SECTION}", "",
             f"`python bench/throughput.py --write` ({r['date']}, {r['machine']}, 2 cores shared with other work). "
             f"Input: {n} frames ({dur / 60:.1f} min at 120 fps: clip {CLIP} forwards and backwards, corrupted "
             "by motion.curves.noise), the actor's character. Graph times run from the source's first message to the "
             "sink's last; start-up (processes, imports, reading the CSV) is reported apart; each offline "
             f"measurement ran {r['repeat']} times, interleaved, and the median is shown (all runs in brackets). "
             "BLAS is single-threaded in every process (OPENBLAS_NUM_THREADS=1: 8 node processes share 2 cores). "
             "Method: bench/throughput.py's docstring.", "",
             "| run | frames a message | start-up (s) | first→last message (s) | frames/s | vs one process | "
             "real-time factor |",
             "|---|---:|---:|---:|---:|---:|---:|",
             f"| one process (same functions) | – | – | {r['inproc_s']:.2f} ({_spread(r['inproc_all'])}) | "
             f"{n / r['inproc_s']:.0f} | 1 | {dur / r['inproc_s']:.1f}x |"]
    for key, label, blk in (("graph240", "graph, offline", 240), ("graph1", "graph, offline", 1)):
        g = r[key]
        fps = n / g["pipeline_s"]
        lines.append(f"| {label} | {blk} | {g['startup_s']:.2f} | {g['pipeline_s']:.2f} ({_spread(r[key + '_all'])}) | "
                     f"{fps:.0f} | {fps / (n / r['inproc_s']):.2f} | {dur / g['pipeline_s']:.1f}x |")
    if r.get("live"):
        g, nl = r["live"], r["live_frames"]
        lines.append(f"| graph, live ({nl} frames) | 1 | {g['startup_s']:.2f} | {g['pipeline_s']:.2f} | "
                     f"{nl / g['pipeline_s']:.0f} | – | {nl / FPS / g['pipeline_s']:.2f}x |")
    lines += ["", "In one process, seconds per stage: "
              + ", ".join(f"{k} {v:.2f}" for k, v in r["stages"].items()) + ".", "",
              f"- The two offline graph runs (240 and 1 frames a message) wrote identical files: "
              f"**{'yes' if r['same_blocks'] else 'NO'}**; the graph's joints.csv against the in-process result: "
              f"largest difference {r['vs_inproc']:.3g} (0 = bit-identical).",
              f"- Targets: graph/one-process ratio ≥ 0.5: **{'met' if r['ratio'] >= 0.5 else 'missed'}** "
              f"({r['ratio']:.2f}); real-time factor ≥ 20x for 120 fps: "
              f"**{'met' if r['rtf'] >= 20 else 'missed'}** ({r['rtf']:.1f}x, offline graph, 240 frames a message)."]
    if r.get("rss"):
        lines += ["", f"Live graph memory (RSS, MB, sampled once a second over {r['live']['pipeline_s']:.0f} s "
                      f"of flat-out running on {r['live_frames']} frames):", "",
                  "| node | after 10 % | middle | end | max | end − 10 % |", "|---|---:|---:|---:|---:|---:|"]
        for node, m in r["rss"].items():
            lines.append(f"| {node} | {m['early']:.1f} | {m['mid']:.1f} | {m['end']:.1f} | {m['max']:.1f} | "
                         f"{m['growth']:+.1f} |")
        flat = all(abs(m["growth"]) <= 10.0 for node, m in r["rss"].items() if node != "sink")
        lines += ["", f"- Flat memory in the live stages (growth ≤ 10 MB): **{'met' if flat else 'missed'}**. "
                  "The sink buffers every frame it writes by design (it writes the files at end of stream); the "
                  "offline stages hold the whole clip by design (they fit it whole)."]
    lines += ["", r.get("notes", "").strip(), ""]
    return "\n".join(lines)


def write_section(text: str, path: Path = results.RESULTS) -> None:
    """Replace (or append) this benchmark's section of RESULTS.md, leaving the other sections alone."""
    results.write_section(SECTION, text, path)

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=5.0, help="length of the offline input")
    ap.add_argument("--live-minutes", type=float, default=3.0, help="length of the live input (0: no live run)")
    ap.add_argument("--work", help="folder for inputs and outputs (default: a temporary one)")
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md")
    ap.add_argument("--quick", action="store_true", help="20 s of input, no live run")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each offline measurement (the median is kept)")
    a = ap.parse_args(argv)
    if a.quick:
        a.minutes, a.live_minutes = 1.0 / 3.0, 0.0
    work = Path(a.work) if a.work else Path(tempfile.mkdtemp(prefix="throughput-", dir="/tmp"))
    csv, ch_path, character = long_input(a.minutes, work)
    graph = with_character(load_graph("positions.yaml"), ch_path)
    g240 = write_graph(graph, work / "positions.yaml")
    g1 = write_graph(json_copy_with(graph, "source", block=1), work / "positions_block1.yaml")

    times, positions, valid, _ = parse_positions_csv(csv.read_text(), str(csv))
    repeat = 1 if a.quick else max(1, a.repeat)
    r = {"frames": len(times), "date": datetime.date.today().isoformat(), "repeat": repeat,
         "machine": f"{platform.machine()}, {platform.python_version()}"}
    # Interleaved: one process, graph (240), graph (1), again; the median of each is kept, so a
    # burst of load on the shared machine hits one run, not one side of the comparison.
    runs = {"inproc": [], "graph240": [], "graph1": []}
    for k in range(repeat):
        joints, _, stages, _ = in_process(times, positions, valid, character, graph)
        runs["inproc"].append((sum(stages.values()), stages))
        print(f"in one process: {sum(stages.values()):.2f} s ({len(times) / sum(stages.values()):.0f} frames/s); "
              + ", ".join(f"{s_} {v:.2f}" for s_, v in stages.items()), flush=True)
        for key, g in (("graph240", g240), ("graph1", g1)):
            res = run_graph(g, csv, work / key)
            runs[key].append(res)
            print(f"{key}: start-up {res['startup_s']:.2f} s, first->last {res['pipeline_s']:.2f} s "
                  f"({len(times) / res['pipeline_s']:.0f} frames/s), total {res['total_s']:.2f} s", flush=True)
    med = sorted(runs["inproc"], key=lambda x: x[0])[len(runs["inproc"]) // 2]
    r["inproc_s"], r["stages"] = med
    r["inproc_all"] = [x[0] for x in runs["inproc"]]
    for key in ("graph240", "graph1"):
        ordered = sorted(runs[key], key=lambda x: x["pipeline_s"])
        r[key] = ordered[len(ordered) // 2]
        r[key + "_all"] = [x["pipeline_s"] for x in runs[key]]
    r["same_blocks"] = files_identical(work / "graph240", work / "graph1")
    _, gj = parse_joints_csv((work / "graph240" / "joints.csv").read_text())
    both = np.isfinite(gj) & np.isfinite(joints)
    r["vs_inproc"] = float(np.max(np.abs(gj[both] - joints[both]))) if both.any() else float("nan")
    if (np.isfinite(gj) != np.isfinite(joints)).any():
        r["vs_inproc"] = float("inf")
    r["ratio"] = r["inproc_s"] / r["graph240"]["pipeline_s"]
    r["rtf"] = len(times) / FPS / r["graph240"]["pipeline_s"]
    print(f"identical across block sizes: {r['same_blocks']}; graph vs one process: {r['vs_inproc']:.3g}; "
          f"ratio {r['ratio']:.2f}, real-time factor {r['rtf']:.1f}x", flush=True)
    if a.live_minutes > 0:
        live_csv, _, _ = long_input(a.live_minutes, work / "live")
        live = with_character(load_graph("positions_live.yaml"), ch_path)
        gl = write_graph(live, work / "positions_live.yaml")
        r["live"] = run_graph(gl, live_csv, work / "live_out", sample_rss=True)
        r["live_frames"] = int(round(a.live_minutes * 60 * FPS))
        r["rss"] = rss_summary(r["live"]["rss"])
        print(f"live: start-up {r['live']['startup_s']:.2f} s, first->last {r['live']['pipeline_s']:.2f} s "
              f"({r['live_frames'] / r['live']['pipeline_s']:.0f} frames/s)", flush=True)
        for node, m in r["rss"].items():
            print(f"  {node:10s} RSS {m['early']:.1f} -> {m['mid']:.1f} -> {m['end']:.1f} MB (max {m['max']:.1f})")
    r["notes"] = NOTES
    if a.write:
        write_section(format_section(r))
        print(f"wrote the '{SECTION}' section of bench/RESULTS.md")
    return 0


def json_copy_with(graph: dict, node_id: str, **params) -> dict:
    from accuracy import with_params

    return with_params(graph, node_id, **params)


NOTES = """
Where the time goes: the offline graph runs its stages one after the other (each fits the whole
clip at its end of stream), so it cannot beat one process; what it adds is the messages (encode,
send, decode, concatenate) and, with one frame a message, the per-message cost on the first edge.
The outlier detection (the running repeated median) and the spline's GCV are most of the work.
The live graph recomputes a window for every frame in three stages (outliers every 12 frames over
1 s, the spline over 0.75 s, the limit filter over 0.7 s), 3-5 ms a frame each on this machine;
its stages run concurrently, but on two shared cores flat out it stays below 120 frames/s: it
keeps up with a live source at the rate in the table, not with 120 fps mocap.
"""


if __name__ == "__main__":
    sys.exit(main())
