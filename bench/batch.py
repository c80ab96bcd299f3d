"""Benchmark of tools.batch: a session's takes one after another against Dask, in one run.

The session (built in a temporary folder): the shared BVH clips (../shared/data/mocap) as clip
takes and three pairs of the Pose2Sim demo (cam01+cam02, cam03+cam04, cam01+cam04) as video
takes, each folder holding its two videos and the lab calibration of all four cameras imported
as the README shows (`python -m tools.calibrate import --from qualisys ... --crop topleft`), so
the video stems pick the pair. Timed, in this order, on the same session:

- sequential: a loop over `python launch.py GRAPH ...`, each take with the very settings
  tools.batch gives it (tools.batch.find_takes; `--compose` as tools.batch.COMPOSE says), into
  its own folder;
- `python -m tools.batch SESSION --out OUT --force` on its LocalCluster (the cluster's start
  counted in the wall time, as a user meets it);
- the same with `--scheduler` to a `dask scheduler` and two `dask worker` processes started
  beforehand on loopback (tools.batch.LoopbackCluster, one thread each).

Each batch run's outputs (every file but log.txt, take.json, the video and the images) must be
byte-identical to the sequential loop's. The engine's own cost per take: empty takes (the launch
an empty interpreter) through tools.batch.run_take on a one-worker LocalCluster, one after
another, less the empty interpreter's own start; and, as a user meets it, tools.batch on one
worker over tiny takes (1.5 s generated walks, 90 frames) against the takes' own launch time
(take.json), and a rerun where every take is unchanged (hashing and the summary alone).

    python bench/batch.py            # prints the figures
    python bench/batch.py --write    # ... and writes the section of bench/RESULTS.md
"""
from __future__ import annotations

import argparse
import datetime
import filecmp
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from tools.batch import COMPOSE, OUTPUT_PARAM, LoopbackCluster, find_takes, launch_argv  # noqa: E402

SECTION = "Batch processing (tools.batch on Dask)"
ORDER_SECTION = "Batch: longest first against the CPU ceiling (issue #26)"
SHARED = ROOT.parent / "shared" / "data"
VIDEO_PAIRS = (("cam01", "cam02"), ("cam03", "cam04"), ("cam01", "cam04"))
CAMERAS = ("cam01", "cam02", "cam03", "cam04")
NOT_COMPARED = {"log.txt", "take.json", "video.mp4", "effectors.png", "joints.png", "report.html"}
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))


def build_session(folder: Path, clips: int | None = None) -> Path:
    """The bench's session: BVH clips (symlinks) and video take folders with the imported calibration."""
    from media.recordings import video_size

    folder.mkdir(parents=True)
    for clip in sorted((SHARED / "mocap").glob("*.bvh"))[:clips]:
        (folder / clip.name).symlink_to(clip)
    demo = SHARED / "pose2sim_demo"
    calib = folder.parent / "calib.yaml"
    sizes = [f"--image-size={c}={'x'.join(map(str, video_size(str(demo / 'videos' / f'{c}.mp4'))))}" for c in CAMERAS]
    subprocess.run([sys.executable, "-m", "tools.calibrate", "import", "--from", "qualisys",
                    str(demo / "calibration" / "Calib.qca.txt"), "--cameras", ",".join(CAMERAS), *sizes,
                    "--crop", "topleft", "--out", str(calib)], cwd=ROOT, check=True, capture_output=True)
    for a, b in VIDEO_PAIRS:
        take = folder / f"demo_{a}_{b}"
        take.mkdir()
        for cam in (a, b):
            (take / f"{cam}.mp4").symlink_to(demo / "videos" / f"{cam}.mp4")
        (take / "calib.yaml").write_bytes(calib.read_bytes())
    return folder


RENDER_TAKES = (("render_walk4", "walk", ("cam1", "cam2", "cam3", "cam4")), ("render_dance3", "dance", ("cam1", "cam2", "cam3")))
# The video takes of different lengths (the order's session): a short cut of one demo pair.
SHORT_TAKE, SHORT_FRAMES = "demo_cam01_cam04", 40


def mixed_session(folder: Path) -> Path:
    """The bench's session and, for takes of different lengths, the renders' four walk cameras and
    three dance cameras (120 frames of 640x480 and 540x960) and the demo pair cam01+cam04 cut to
    its first SHORT_FRAMES frames (session.yaml capture.max_frames)."""
    build_session(folder)
    render = SHARED / "render"
    for name, clip, cams in RENDER_TAKES:
        take = folder / name
        take.mkdir()
        for cam in cams:
            (take / f"{cam}.mp4").symlink_to(render / clip / "videos" / f"{cam}.mp4")
        (take / "calib.yaml").symlink_to(render / clip / "calib.yaml")
    (folder / "session.yaml").write_text(f"takes:\n  {SHORT_TAKE}: {{set: [capture.max_frames={SHORT_FRAMES}]}}\n")
    return folder


def size_cost(take) -> float:
    """tools.batch's order before issue #26's change (main at fb3a3ea): a video take before any
    clip, then by the bytes of its inputs (the demo's cam03/cam04 files are 4x cam01's for the same frames)."""
    size = sum(Path(p).stat().st_size for p in take.inputs)
    return (1e12 if take.kind == "video" else 0.0) + size


def batch_ordered(session: Path, out: Path, cost: str, *extra) -> tuple[float, int, str]:
    """tools.batch with its take order from `cost` ("work": its own, take_cost; "size": size_cost)."""
    code = ("import sys; import tools.batch as b; from bench.batch import size_cost; "
            f"b.take_cost = size_cost if {cost!r} == 'size' else b.take_cost; sys.exit(b.main(sys.argv[1:]))")
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", code, str(session), "--out", str(out), "--no-progress", "--force", *extra],
                       cwd=ROOT, env=ENV, capture_output=True, text=True)
    return time.perf_counter() - t0, r.returncode, r.stdout + r.stderr


ORDER_RUNS = (("before: bytes order (main), 1 take a worker", "size", ()),
              ("longest first (tools.batch.take_cost), 1 take a worker", "work", ()),
              ("longest first, 2 takes a worker", "work", ("--takes-per-worker", "2")))


def run_orders(work: Path) -> dict:
    """The sequential loop, then tools.batch on its LocalCluster in ORDER_RUNS' ways, on one mixed session."""
    from tools.batch import take_cost

    session = mixed_session(work / "session")
    takes = find_takes(session)[0]
    load0 = os.getloadavg()
    seq_out = work / "seq"
    seq_out.mkdir()
    seq_wall, seq_status, seq_cpu = sequential(session, seq_out)
    print(f"sequential: {seq_wall:.1f} s, {seq_cpu:.1f} CPU s {seq_status}", flush=True)
    runs = []
    for i, (label, cost, extra) in enumerate(ORDER_RUNS):
        out = work / f"batch{i}"
        wall, code, text = batch_ordered(session, out, cost, *extra)
        times = {t.name: json.loads((out / t.name / "take.json").read_text())["time_s"]
                 for t in takes if (out / t.name / "take.json").exists()}
        runs.append({"label": label, "wall": wall, "code": code, "diff": differing(seq_out, out), "times": times,
                     "text": text[-1500:]})
        print(f"{label}: {wall:.1f} s exit {code}", flush=True)
    return {"date": datetime.datetime.now().strftime("%Y-%m-%d %H:%M"), "machine": results.machine(
                f"dask {__import__('distributed').__version__}"),
            "load": (load0, os.getloadavg()), "takes": [t.name for t in takes], "seq": seq_wall, "seq_cpu": seq_cpu,
            "cores": os.cpu_count(), "seq_status": seq_status, "runs": runs,
            "order_work": [t.name for t in sorted(takes, key=lambda t: -take_cost(t))],
            "order_size": [t.name for t in sorted(takes, key=lambda t: -size_cost(t))],
            "cost": {t.name: take_cost(t) for t in takes}}


def format_orders(r: dict) -> str:
    ceiling = r["seq"] / (r["seq_cpu"] / r["cores"])
    lines = [f"## {ORDER_SECTION}", "",
             f"`python bench/batch.py --orders --write` ({r['date']}, {r['machine']}; load average "
             f"{r['load'][0][0]:.1f} at the start, {r['load'][1][0]:.1f} at the end: other work shares the 2 cores, "
             "so the figures are ratios in this one run). Session: " + ", ".join(r["takes"]) + " (BVH clips of "
             f"../shared/data/mocap; the Pose2Sim demo pairs, {SHORT_TAKE} cut to its first {SHORT_FRAMES} frames; the "
             "renders' walk with its 4 cameras and dance with cameras 1-3). Target (issue #26): speed-up >= 0.9 x "
             "(sequential wall / (sequential CPU s / cores)).", "",
             f"Sequential loop over launch.py: {r['seq']:.1f} s wall, {r['seq_cpu']:.1f} CPU s of its processes on "
             f"{r['cores']} cores: the ceiling {ceiling:.2f}x, the target {0.9 * ceiling:.2f}x. "
             f"Exit status {sorted(set(r['seq_status'].values()))}.", "",
             "| tools.batch, LocalCluster (2 workers; its start included) | wall (s) | speed-up | share of the ceiling | target | outputs as the loop's |",
             "|---|---:|---:|---:|---|---|"]
    for run in r["runs"]:
        speed = r["seq"] / run["wall"]
        lines.append(f"| {run['label']} (exit {run['code']}) | {run['wall']:.1f} | {speed:.2f}x | {speed / ceiling:.2f} | "
                     f"{'**met**' if speed >= 0.9 * ceiling else '**missed**'} | "
                     f"{'identical' if not run['diff'] else 'differ: ' + ', '.join(run['diff'])} |")
    lines += ["", "Order, first started first: bytes (before) " + ", ".join(r["order_size"]) + "; the work estimate "
              "(after) " + ", ".join(f"{n} {r['cost'][n]:.0f}" for n in r["order_work"]) + " (tools.batch.take_cost, s).",
              "", "Each take's launch.py time (s) in each run: " + "; ".join(
                  f"{run['label'].split(',')[0].split(':')[0]}: " + ", ".join(f"{k} {v:.1f}" for k, v in run["times"].items())
                  for run in r["runs"]) + "."]
    return "\n".join(lines)


def tiny_session(folder: Path, n: int) -> Path:
    from motion.capture.synthetic import generated_walk
    from motion.formats.tables import format_positions_csv

    folder.mkdir(parents=True)
    for i in range(n):
        t, _, p = generated_walk(1.5, 60.0, seed=i)   # the body estimate needs 1 s
        (folder / f"tiny{i:02d}.csv").write_text(format_positions_csv(t, p))
    return folder


def children_cpu_s() -> float:
    """CPU seconds (user + system) of every finished and reaped descendant so far: a launch's
    node processes are reaped by its supervisor, so a take's whole graph is counted."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def sequential(session: Path, out: Path) -> tuple[float, dict, float]:
    """A loop over launch.py, each take with tools.batch's settings: (wall s, {take: exit status},
    CPU s of the takes' processes)."""
    takes, _ = find_takes(session)
    status = {}
    cpu0 = children_cpu_s()
    t0 = time.perf_counter()
    for t in takes:
        argv = launch_argv(ROOT / "launch.py", ROOT / t.graph, t.sets + [f"{OUTPUT_PARAM[t.graph]}={out / t.name}"],
                           COMPOSE)
        with open(out.parent / f"seq-{t.name}.log", "wb") as log:
            status[t.name] = subprocess.run(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT).returncode
    return time.perf_counter() - t0, status, children_cpu_s() - cpu0


def batch(session: Path, out: Path, *extra) -> tuple[float, int, str]:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "tools.batch", str(session), "--out", str(out), "--no-progress", *extra],
                       cwd=ROOT, env=ENV, capture_output=True, text=True)
    return time.perf_counter() - t0, r.returncode, r.stdout + r.stderr


def differing(reference: Path, out: Path) -> list[str]:
    """Files of the reference's takes that are missing from `out` or differ (byte for byte)."""
    bad = []
    for take in sorted(p for p in reference.iterdir() if p.is_dir()):
        for f in sorted(take.iterdir()):
            if f.name in NOT_COMPARED:
                continue
            g = out / take.name / f.name
            if not g.exists() or not filecmp.cmp(f, g, shallow=False):
                bad.append(f"{take.name}/{f.name}")
    return bad


def local_cluster_start() -> float:
    """Seconds to start and close tools.batch's LocalCluster (one worker a core) in a fresh interpreter."""
    code = ("import time; t=time.perf_counter(); from tools.batch import connect; c=connect(None, None); "
            "n=len(c.scheduler_info()['workers']); print(time.perf_counter()-t); c.cluster.close(); c.close()")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=ENV, capture_output=True, text=True, check=True)
    return float(r.stdout.strip().splitlines()[-1])


def empty_takes(work: Path, n: int) -> dict:
    """The engine alone: `n` empty takes (the launch an empty `python -c ""`) through run_take on a
    one-worker LocalCluster, one after another; seconds a take beyond the empty interpreter's own
    start (timed alone here, `n` times)."""
    from tools.batch import connect, run_take

    t0 = time.perf_counter()
    for _ in range(n):
        subprocess.run([sys.executable, "-c", ""], check=True)
    interpreter = (time.perf_counter() - t0) / n
    client = connect(None, 1)
    try:
        specs = [{"take": f"empty{i:02d}", "kind": "clip", "graph": "", "sets": [], "hash": "", "truth": None,
                  "output_param": "none.dir", "out": str(work / "empty" / f"empty{i:02d}"), "launch": "-c",
                  "cwd": str(ROOT)} for i in range(n)]
        client.submit(run_take, dict(specs[0], out=str(work / "empty" / "warm")), pure=False).result()
        t0 = time.perf_counter()
        records = client.gather(client.map(run_take, specs, pure=False))
        wall = time.perf_counter() - t0
    finally:
        cluster = client.cluster
        client.close()
        cluster.close()
    assert all(r["exit_code"] == 0 for r in records), records
    return {"n": n, "wall": wall, "interpreter": interpreter, "per_take": wall / n - interpreter}


def engine_cost(work: Path, n: int) -> dict:
    """tools.batch as a user runs it over `n` tiny takes on one worker: what it adds to the takes'
    own launch.py time, per take (its start, the cluster's, hashing, the summary), and a rerun."""
    session = tiny_session(work / "tiny", n)
    out = work / "tiny-out"
    start = local_cluster_start()
    wall, code, text = batch(session, out, "--workers", "1", "--force")
    takes = [json.loads((out / f"tiny{i:02d}" / "take.json").read_text()) for i in range(n)]
    launch = sum(t["time_s"] for t in takes)
    rerun, _, _ = batch(session, out, "--workers", "1")
    return {"n": n, "wall": wall, "start": start, "launch": launch, "exit": code,
            "per_take": (wall - launch) / n, "rerun": rerun, "rerun_per_take": rerun / n,
            "empty": empty_takes(work, 20)}


def run(work: Path) -> dict:
    session = build_session(work / "session")
    n_takes = len(find_takes(session)[0])
    load0 = os.getloadavg()
    seq_out = work / "seq"
    seq_out.mkdir()
    seq_wall, seq_status, seq_cpu = sequential(session, seq_out)
    print(f"sequential: {seq_wall:.1f} s, {seq_cpu:.1f} CPU s {seq_status}", flush=True)
    local_wall, local_code, local_text = batch(session, work / "local", "--force")
    print(f"LocalCluster: {local_wall:.1f} s exit {local_code}", flush=True)
    logs = work / "dask-logs"
    logs.mkdir()
    with LoopbackCluster(logs, workers=2, env=ENV) as cluster:
        sched_wall, sched_code, sched_text = batch(session, work / "sched", "--force", "--scheduler", cluster.address)
    print(f"scheduler + 2 workers: {sched_wall:.1f} s exit {sched_code}", flush=True)
    engine = engine_cost(work, 8)
    print(f"engine: {engine}", flush=True)
    load1 = os.getloadavg()
    times = {name: json.loads((work / "local" / name / "take.json").read_text())["time_s"]
             for name in seq_status if (work / "local" / name / "take.json").exists()}
    return {"date": datetime.datetime.now().strftime("%Y-%m-%d %H:%M"), "machine": results.machine(
                f"dask {__import__('distributed').__version__}"),
            "uptime": subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip(),
            "load": (load0, load1), "takes": n_takes, "seq": seq_wall, "seq_cpu": seq_cpu, "cores": os.cpu_count(), "seq_status": seq_status,
            "local": local_wall, "local_code": local_code, "sched": sched_wall, "sched_code": sched_code,
            "local_diff": differing(seq_out, work / "local"), "sched_diff": differing(seq_out, work / "sched"),
            "engine": engine, "take_times": times, "local_text": local_text[-1500:], "sched_text": sched_text[-1500:]}


def format_section(r: dict) -> str:
    e = r["engine"]
    speed_local, speed_sched = r["seq"] / r["local"], r["seq"] / r["sched"]
    sched_vs_local = r["sched"] / r["local"]
    clips = sum(1 for n in r["seq_status"] if not n.startswith("demo_"))

    def met(ok):
        return "**met**" if ok else "**missed**"

    same = not r["local_diff"] and not r["sched_diff"]
    # No schedule on `cores` cores finishes the takes' CPU work in less than cpu / cores seconds.
    ceiling = r["seq"] / (r["seq_cpu"] / r["cores"])
    return "\n".join([
        f"## {SECTION}", "",
        f"`python bench/batch.py --write` ({r['date']}, {r['machine']}; `uptime` at the end: {r['uptime']}; "
        f"load average {r['load'][0][0]:.1f} at the start, {r['load'][1][0]:.1f} at the end; anything else "
        "running shares the 2 cores, so the figures are ratios measured in this one run). "
        f"Session: {r['takes']} takes, {clips} BVH clips (../shared/data/mocap, graphs/positions.yaml) and "
        f"{r['takes'] - clips} Pose2Sim demo pairs ({', '.join('+'.join(p) for p in VIDEO_PAIRS)}; graphs/video.yaml, "
        "the lab calibration of the four cameras imported with tools.calibrate import). Method: bench/batch.py's docstring.",
        "",
        "| run | wall (s) | vs sequential |",
        "|---|---:|---:|",
        f"| sequential loop over launch.py | {r['seq']:.1f} | 1 |",
        f"| tools.batch, LocalCluster (2 workers x 1 thread; its start included) | {r['local']:.1f} | {speed_local:.2f}x |",
        f"| tools.batch --scheduler, scheduler + 2 workers on loopback (started beforehand) | {r['sched']:.1f} | "
        f"{speed_sched:.2f}x |",
        "",
        "Per take in the LocalCluster run (s, launch.py alone): " + ", ".join(f"{k} {v:.1f}" for k, v in r["take_times"].items())
        + f". Exit status: sequential {sorted(set(r['seq_status'].values()))}, LocalCluster {r['local_code']}, "
        f"scheduler {r['sched_code']}.",
        "",
        f"- Outputs identical to the sequential loop's (every CSV, summary.json, actor.yaml, BVH; not the video, "
        f"plots, report and logs): {met(same)}" + ("" if same else f" (differ: {r['local_diff'] + r['sched_diff']})") + ".",
        f"- ≥ 1.6x the sequential loop on 2 cores: {met(speed_local >= 1.6)} ({speed_local:.2f}x LocalCluster, "
        f"{speed_sched:.2f}x scheduler). The sequential loop's processes used {r['seq_cpu']:.1f} CPU s in its "
        f"{r['seq']:.1f} s wall: on {r['cores']} cores no engine can finish that work in under "
        f"{r['seq_cpu'] / r['cores']:.1f} s, so {ceiling:.2f}x is the most any can give this session here "
        "(a video take's two detector processes already keep both cores busy).",
        f"- The scheduler path within 10 % of the LocalCluster's: {met(abs(sched_vs_local - 1) <= 0.10)} "
        f"({sched_vs_local:.2f} of its wall time; the LocalCluster's includes its own start).",
        f"- Engine cost per take < 0.5 s: {met(e['empty']['per_take'] < 0.5)} ({e['empty']['per_take']:.3f} s: "
        f"{e['empty']['n']} empty takes, the launch an empty `python -c \"\"`, through tools.batch.run_take on a "
        f"one-worker LocalCluster one after another, {e['empty']['wall']:.1f} s, less the empty interpreter's "
        f"own {e['empty']['interpreter']:.3f} s a take). As a user runs it, over {e['n']} tiny takes (1.5 s walks) "
        f"on one worker: {e['wall']:.1f} s wall for {e['launch']:.1f} s of the takes' own launch.py, "
        f"{e['per_take']:.2f} s a take beyond them, with the fixed costs (the interpreter, imports, the "
        f"LocalCluster's start, {e['start']:.1f} s alone) shared out; a rerun with every take unchanged (hashes "
        f"and the summary only): {e['rerun']:.1f} s in all (exit {e['exit']}).",
    ])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md")
    ap.add_argument("--orders", action="store_true", help="the take orders on a mixed session instead (its own section)")
    ap.add_argument("--keep", metavar="DIR", help="work in DIR (kept) instead of a temporary folder")
    a = ap.parse_args(argv)
    if not (SHARED / "mocap").is_dir() or not (SHARED / "pose2sim_demo").is_dir():
        print(f"the shared data is not at {SHARED} (mocap/ and pose2sim_demo/)", file=sys.stderr)
        return 2
    how = run_orders if a.orders else run
    if a.keep:
        work = Path(a.keep)
        work.mkdir(parents=True, exist_ok=False)
        r = how(work)
    else:
        with tempfile.TemporaryDirectory(prefix="bench-batch-") as tmp:
            r = how(Path(tmp))
    if a.orders:
        results.print_and_write(ORDER_SECTION, format_orders(r), a.write)
    else:
        results.print_and_write(SECTION, format_section(r), a.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
