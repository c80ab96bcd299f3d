"""Benchmark of the motion pipeline's accuracy: the real positions graph on corrupted real mocap.

For each clip in ../shared/data/mocap/:
- truth: the clean end-effector tracks in the shared frame (motion.bvh.clip_effector_tracks), a
  character fitted to the actor (motion.bvh.fit_character_to_actor, written to a YAML and set on
  every node's `character`), scaled by the scaler's own rule (character / actor head height,
  which is exactly 1 for the actor's own character) and the joint angles of those tracks by
  motion.ik.solve_ik;
- input: a noisy copy with a fixed seed (motion.noise.corrupt_tracks: 5 mm noise across and
  15 mm along the depth of a camera in front, 2 % dropouts, 4 % gross outliers in bursts of
  1-4 frames displaced 15-40 cm), written as a positions CSV;
- runs, each `python launch.py GRAPH` in a subprocess (the real graph, its real processes):
  the pipeline offline (graphs/positions.yaml) and live (graphs/positions_live.yaml); the
  baselines as swapped-in nodes of the same graph (outlier_filter + spline_fitter replaced by a
  `smoother` node: none, hampel_butterworth = Pose2Sim's default, one_euro, kalman_rts); the
  oracle (the noisy CSV with the known outliers removed -> smoother butterworth 6 Hz); the
  same runs again with the scaler given the clean clip's actor head height (`@true scale`: a
  diagnosis, the error the scale estimate adds); and the pipeline on the clean clip itself (the
  BVH) for the rejection rates of clean motion.

Metrics, from the files the graph writes: end-effector RMSE (mm) of effectors.csv against the
scaled clean tracks; joint-angle RMSE (degrees, differences wrapped to ±180°) against the truth's
angles, plain, and pose-matched (a limb's (θ1, θ2, θ3) and (θ1+180°, 180°-θ2, -θ3) are the same
pose: each limb-frame is compared in the representation nearer the truth), and pose-matched away
from the model's singular frames (±3 frames around a truth angle stepping > 20° in one frame: θ1
spinning as a hand or foot passes under its base, or the elbow/knee flipping side); outlier recall
and false-positive rate (flags.csv against the truth mask); frames covered (input frames with all
15 joint values in joints.csv); on the clean clips, limb-frames rejected by length or joint limits.

    python bench/accuracy.py              # full run, prints the tables
    python bench/accuracy.py --write      # ... and writes the section of bench/RESULTS.md and the plot
    python bench/accuracy.py --quick      # one short clip, offline pipeline and one baseline
"""
from __future__ import annotations

import os

# One BLAS thread per process (inherited by every node): 8 node processes share 2 cores.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import csv
import datetime
import io
import json
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from motion.body import EFFECTORS, Character  # noqa: E402
from motion.bvh import clip_effector_tracks, fit_character_to_actor, parse_bvh  # noqa: E402
from motion.ik import pose_angle_difference, solve_ik, wrap180  # noqa: E402
from motion.noise import corrupt_tracks  # noqa: E402
from motion.scaling import estimate_actor_head_height, head_height_scale  # noqa: E402
from motion.tables import format_positions_csv, parse_joints_csv, parse_positions_csv  # noqa: E402
from bench import results  # noqa: E402

MOCAP = ROOT.parent / "shared" / "data" / "mocap"
SECTION = "Motion pipeline accuracy"
# Node types whose `character` parameter must name the same character.
CHARACTER_NODE_TYPES = ("scaler", "length_check", "ik_solver", "csv_sink", "renderer")
BASELINES = ("none", "hampel_butterworth", "one_euro", "kalman_rts")
WALKS = ("07_03", "16_15", "xia_neutral_walk_01")
SINGULAR_STEP_DEG = 20.0
SINGULAR_HALF_WIDTH = 3
PLOT_CLIP = "07_03"
TRUE_SCALE = "@true scale"


# ---- graphs and launches (bench/throughput.py uses these too) --------------------------------


def load_graph(name: str) -> dict:
    """A graph of graphs/ as a plain dict (yaml.safe_load)."""
    return yaml.safe_load((ROOT / "graphs" / name).read_text())


def with_character(graph: dict, character_path) -> dict:
    """The graph with `character` set on every node that has one."""
    from nodes import node_class

    out = json.loads(json.dumps(graph))
    for n in out["nodes"]:
        if n["type"] in CHARACTER_NODE_TYPES and "character" in node_class(n["type"]).params:
            n.setdefault("params", {})["character"] = str(character_path)
    return out


def with_params(graph: dict, node_id: str, **params) -> dict:
    out = json.loads(json.dumps(graph))
    for n in out["nodes"]:
        if n["id"] == node_id:
            n.setdefault("params", {}).update(params)
            return out
    raise KeyError(f"no node {node_id!r} in graph {graph.get('name')!r}")


def baseline_graph(graph: dict, method: str, **params) -> dict:
    """The positions graph with outlier_filter + spline_fitter replaced by a `smoother` node."""
    out = json.loads(json.dumps(graph))
    nodes = []
    for n in out["nodes"]:
        if n["id"] in ("outliers", "spline"):
            continue
        if n["id"] == "scaler":
            nodes.append({"id": "smoother", "type": "smoother", "params": {"method": method, **params},
                          "inputs": {"effectors": "source/effectors"}, "outputs": {"effectors": "EffectorFrame"}})
            n["inputs"] = {"effectors": "smoother/effectors"}
        if n["id"] == "ik":
            n["inputs"] = {"effectors": "lengths/effectors"}
        nodes.append(n)
    out["nodes"] = nodes
    out["name"] = f"{graph.get('name', 'positions')}_{method}"
    return out


def write_graph(graph: dict, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(graph, sort_keys=False))
    return path


@dataclass
class Launch:
    returncode: int
    stderr: str
    wall_s: float
    started: float          # wall time (time.time()) when the launch process was started


def launch(graph_path, source, out_dir, sets=(), timeout_s: float = 1800.0) -> Launch:
    """`python launch.py GRAPH --set source.path=SOURCE --set sink.dir=OUT_DIR` in a subprocess."""
    cmd = [sys.executable, str(ROOT / "launch.py"), str(graph_path), "--set", f"source.path={source}",
           "--set", f"sink.dir={out_dir}", "--no-progress"]
    for s in sets:
        cmd += ["--set", s]
    started = time.time()
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout_s)
    return Launch(proc.returncode, proc.stderr, time.monotonic() - t0, started)


@dataclass
class RunFiles:
    """What a positions graph wrote."""

    joint_times: np.ndarray
    joints: np.ndarray          # (M, 15)
    effector_times: np.ndarray
    effectors: np.ndarray       # (M, 5, 3)
    flag_times: np.ndarray
    flags: np.ndarray           # (N, 5) words
    summary: dict


def read_run(out_dir) -> RunFiles:
    out = Path(out_dir)
    jt, j = parse_joints_csv((out / "joints.csv").read_text(), str(out / "joints.csv"))
    et, e, _, _ = parse_positions_csv((out / "effectors.csv").read_text(), str(out / "effectors.csv"))
    rows = list(csv.reader(io.StringIO((out / "flags.csv").read_text())))
    if rows[0] != ["time", *EFFECTORS]:
        raise ValueError(f"{out / 'flags.csv'}: header {rows[0]}, expected time,{','.join(EFFECTORS)}")
    ft = np.array([float(r[0]) for r in rows[1:]])
    flags = np.array([r[1:] for r in rows[1:]], dtype=object).reshape(-1, 5)
    return RunFiles(jt, j, et, e, ft, flags, json.loads((out / "summary.json").read_text()))


# ---- the clips, their truth and their corruption ---------------------------------------------

@dataclass
class Clip:
    name: str
    path: Path
    times: np.ndarray
    clean: np.ndarray           # (N, 5, 3) scaled to the character (scale ~ 1)
    character: Character
    truth_joints: np.ndarray    # (N, 15)
    scale: float
    actor_head_height: float
    noisy: np.ndarray = field(default=None)
    noisy_valid: np.ndarray = field(default=None)
    truth_outliers: np.ndarray = field(default=None)


def load_clip(path: Path, seed: int) -> Clip:
    tracks = clip_effector_tracks(parse_bvh(path.read_text(), str(path)), str(path))
    character = fit_character_to_actor(tracks)
    valid = np.isfinite(tracks.positions).all(axis=2)
    actor = estimate_actor_head_height(tracks.positions, valid)
    scale = head_height_scale(character.head_height, actor)
    clean = tracks.positions * scale
    truth = solve_ik(clean, valid, character).joints
    noisy, nvalid, outliers = corrupt_tracks(tracks.times, tracks.positions, seed)
    return Clip(path.stem, path, tracks.times, clean, character, truth, scale, actor, noisy, nvalid, outliers)


def write_inputs(clip: Clip, work: Path) -> dict:
    """The clip's character YAML and input CSVs (noisy; noisy with the known outliers removed)."""
    work.mkdir(parents=True, exist_ok=True)
    ch = work / "character.yaml"
    ch.write_text(yaml.safe_dump(clip.character.to_dict(), sort_keys=False))
    noisy = np.where(clip.noisy_valid[..., None], clip.noisy, np.nan)
    (work / "noisy.csv").write_text(format_positions_csv(clip.times, noisy))
    oracle = np.where((clip.noisy_valid & ~clip.truth_outliers)[..., None], clip.noisy, np.nan)
    (work / "oracle.csv").write_text(format_positions_csv(clip.times, oracle))
    return {"character": ch, "noisy": work / "noisy.csv", "oracle": work / "oracle.csv"}


# ---- metrics ---------------------------------------------------------------------------------

def match_rows(times, reference_times, tol: float = 1e-6) -> np.ndarray:
    """Index into reference_times of each of `times` (-1 where none is within tol)."""
    ref = np.asarray(reference_times)
    i = np.clip(np.searchsorted(ref, times), 0, len(ref) - 1)
    j = np.clip(i - 1, 0, len(ref) - 1)
    k = np.where(np.abs(ref[j] - times) < np.abs(ref[i] - times), j, i)
    return np.where(np.abs(ref[k] - times) <= tol, k, -1)


def effector_rmse_mm(run: RunFiles, clip: Clip) -> float:
    k = match_rows(run.effector_times, clip.times)
    ok = k >= 0
    d = np.linalg.norm(run.effectors[ok] - clip.clean[k[ok]], axis=-1)
    d = d[np.isfinite(d)]
    return float(np.sqrt(np.mean(d ** 2)) * 1000.0) if d.size else float("nan")


def singular_frames(truth_joints: np.ndarray) -> np.ndarray:
    """(N, 4) limb-frames within SINGULAR_HALF_WIDTH of a truth angle stepping > SINGULAR_STEP_DEG."""
    a = truth_joints[:, 3:].reshape(-1, 4, 3)
    step = (np.abs(wrap180(np.diff(a, axis=0))) > SINGULAR_STEP_DEG).any(axis=2)   # (N-1, 4)
    mark = np.zeros((len(a), 4), dtype=bool)
    for s in range(-SINGULAR_HALF_WIDTH, SINGULAR_HALF_WIDTH + 1):
        for lo in (0, 1):  # a step between frames f and f+1 marks both
            idx = np.arange(len(step)) + lo + s
            keep = (idx >= 0) & (idx < len(a))
            mark[idx[keep]] |= step[keep]
    return mark


def angle_errors(run: RunFiles, clip: Clip) -> dict:
    """Joint-angle RMSEs (degrees): plain wrapped, pose-matched, pose-matched off singular frames."""
    k = match_rows(run.joint_times, clip.times)
    ok = k >= 0
    got, ref = run.joints[ok], clip.truth_joints[k[ok]]
    plain = wrap180(got[:, 3:] - ref[:, 3:]).reshape(-1, 4, 3)
    matched = pose_angle_difference(got, ref).reshape(-1, 4, 3)
    away = ~singular_frames(clip.truth_joints)[k[ok]]

    def rms(x):
        x = x[np.isfinite(x)]
        return float(np.sqrt(np.mean(x ** 2))) if x.size else float("nan")

    return {"plain": rms(plain), "matched": rms(matched), "away": rms(matched[away]),
            "singular_share": float(1.0 - away.mean())}


def truth_flips(truth_joints: np.ndarray) -> np.ndarray:
    """(N-1, 4): between frames f and f+1 the truth's *pose* steps (θ2 or θ3 moving > 20° in one
    frame once the representation is matched), i.e. the elbow or knee changes side."""
    step = pose_angle_difference(truth_joints[1:], truth_joints[:-1]).reshape(-1, 4, 3)
    return (np.abs(step[..., 1:]) > SINGULAR_STEP_DEG).any(axis=2)


def angle_budget(clip: Clip) -> dict:
    """Where the walks' joint-angle error comes from, with the offline stages in one process
    (bench/throughput.py's in_process, the library functions the graph's nodes call): pose-matched
    RMSE of the pipeline, then with the feet, and the head and feet, put exactly in place of the
    fitted ones before the IK; and the share of the squared error carried by the limb-frames on
    either side of the truth's own elbow/knee side flips."""
    from bench.throughput import in_process

    graph = load_graph("positions.yaml")
    noisy = np.where(clip.noisy_valid[..., None], clip.noisy, np.nan)
    out = {}
    for name, given in (("pipeline", ()), ("feet exact", (3, 4)), ("head and feet exact", (0, 3, 4))):
        exact = None
        if given:
            exact = np.full_like(clip.clean, np.nan)
            exact[:, list(given)] = clip.clean[:, list(given)]
        joints, _, _ = in_process(clip.times, noisy, clip.noisy_valid, clip.character, graph, exact=exact)
        d = pose_angle_difference(joints, clip.truth_joints).reshape(-1, 4, 3)
        out[name] = float(np.sqrt(np.nanmean(d ** 2)))
        if name == "pipeline":
            flip = truth_flips(clip.truth_joints)
            beside = np.zeros(d.shape[:2], dtype=bool)   # the limb-frames on either side of a flip
            beside[:-1] |= flip
            beside[1:] |= flip
            sq = np.nansum(d ** 2, axis=2)
            out["flip_share"] = float(beside.mean())
            out["flip_error_share"] = float(sq[beside].sum() / sq.sum())
            out["without_flips"] = float(np.sqrt(np.nanmean(d[~beside] ** 2)))
            # a flip is on time when the pipeline's pose matches the truth's on both of its frames
            f, limb = np.nonzero(flip)
            near = np.abs(d[..., 1:]).max(axis=2) < SINGULAR_STEP_DEG
            out["flips"] = int(f.size)
            out["flips_on_time"] = int((near[f, limb] & near[f + 1, limb]).sum())
    # The same noise level (5 mm across, 15 mm along the depth) without dropouts or outliers, five
    # other seeds: how much of the figure is which frames the noise happens to put a flip on.
    spread = []
    for seed in range(5):
        noisy_only, valid, _ = corrupt_tracks(clip.times, clip.clean / clip.scale, 500 + seed,
                                              dropout_rate=0.0, outlier_rate=0.0)
        joints, _, _ = in_process(clip.times, noisy_only, valid, clip.character, graph)
        spread.append(float(np.sqrt(np.nanmean(pose_angle_difference(joints, clip.truth_joints) ** 2))))
    out["noise_only_seeds"] = spread
    return out


def outlier_scores(run: RunFiles, clip: Clip) -> tuple[float, float]:
    """(recall, false-positive rate) of the `outlier` flags against the truth mask."""
    k = match_rows(run.flag_times, clip.times)
    if (k < 0).any() or len(k) != len(clip.times):
        raise ValueError(f"{clip.name}: flags.csv rows do not match the input frames")
    flagged = run.flags == "outlier"
    truth = clip.truth_outliers[k]
    seen = clip.noisy_valid[k]
    recall = float((flagged & truth).sum() / max(truth.sum(), 1))
    fp = float((flagged & ~truth & seen).sum() / max((~truth & seen).sum(), 1))
    return recall, fp


def coverage(run: RunFiles, clip: Clip) -> float:
    k = match_rows(run.joint_times, clip.times)
    complete = np.isfinite(run.joints).all(axis=1) & (k >= 0)
    return float(np.unique(k[complete]).size / len(clip.times))


# ---- the benchmark ---------------------------------------------------------------------------

@dataclass
class Result:
    clip: str
    variant: str
    eff_mm: float
    angles: dict
    recall: float | None
    fp: float | None
    covered: float
    summary: dict
    wall_s: float


def run_variant(name: str, graph: dict, source: Path, clip: Clip, work: Path, with_outliers: bool) -> Result:
    gpath = write_graph(graph, work / f"{name}.yaml")
    out = work / name
    res = launch(gpath, source, out)
    if res.returncode != 0:
        raise RuntimeError(f"{clip.name} {name}: launch.py exited {res.returncode}:\n{res.stderr[-3000:]}")
    run = read_run(out)
    rec, fp = outlier_scores(run, clip) if with_outliers else (None, None)
    return Result(clip.name, name, effector_rmse_mm(run, clip), angle_errors(run, clip), rec, fp,
                  coverage(run, clip), run.summary, res.wall_s)


def clean_rejections(clip: Clip, graph: dict, work: Path) -> dict:
    """The offline pipeline on the clean BVH itself: limb-frames rejected, outliers flagged."""
    gpath = write_graph(graph, work / "clean.yaml")
    res = launch(gpath, clip.path, work / "clean")
    if res.returncode != 0:
        raise RuntimeError(f"{clip.name} clean: launch.py exited {res.returncode}:\n{res.stderr[-3000:]}")
    run = read_run(work / "clean")
    s = run.summary
    limb_frames = 4 * s["frames_in"]
    out = {"frames": s["frames_in"], "length": s["rejected"]["length"], "joint_limit": s["rejected"]["joint_limit"],
           "rejected_share": (s["rejected"]["length"] + s["rejected"]["joint_limit"]) / limb_frames,
           "outlier_flags": s["rejected"]["outlier"], "scale": s["scale"],
           "eff_mm": effector_rmse_mm(run, clip), "angles": angle_errors(run, clip)}
    # the same with the paper's coarser angle averaging (50 ms intervals), to show what it costs
    gpath = write_graph(with_params(graph, "limits", interval_s=0.05), work / "clean_avg50.yaml")
    res = launch(gpath, clip.path, work / "clean_avg50")
    if res.returncode != 0:
        raise RuntimeError(f"{clip.name} clean_avg50: launch.py exited {res.returncode}:\n{res.stderr[-3000:]}")
    run = read_run(work / "clean_avg50")
    out["avg50_eff_mm"], out["avg50_angles"] = effector_rmse_mm(run, clip), angle_errors(run, clip)
    return out


def bench_clip(path: Path, index: int, work: Path, variants, true_scale: bool = True) -> tuple[list[Result], dict, Clip]:
    """Every variant on one clip; with true_scale, each also with the scaler given the clean
    clip's actor head height (suffix `@true scale`: a diagnosis, the error the scale estimate adds)."""
    clip = load_clip(path, seed=1000 + index)
    files = write_inputs(clip, work)
    base = with_character(load_graph("positions.yaml"), files["character"])
    live = with_character(load_graph("positions_live.yaml"), files["character"])
    runs = []
    if "pipeline" in variants:
        runs.append(("pipeline", base, files["noisy"], True))
    if "live" in variants:
        runs.append(("pipeline_live", live, files["noisy"], True))
    for m in BASELINES:
        if m in variants:
            runs.append((m, baseline_graph(base, m), files["noisy"], False))
    if "oracle" in variants:
        runs.append(("oracle", baseline_graph(base, "butterworth", cutoff_hz=6.0), files["oracle"], False))
    results = []
    for name, graph, source, outliers in runs:
        results.append(run_variant(name, graph, source, clip, work, outliers))
        if true_scale:
            fixed = with_params(graph, "scaler", actor_head_height=clip.actor_head_height)
            results.append(run_variant(name + TRUE_SCALE, fixed, source, clip, work, outliers))
    clean = clean_rejections(clip, base, work) if "clean" in variants else {}
    return results, clean, clip


def plot_clip(clip: Clip, work: Path, png: Path) -> Path:
    """Raw (noisy, outliers marked), filtered (length rejections marked), fitted and true curves."""
    from viz.plots import plot_effector_curves

    run = read_run(work / "pipeline")
    scale = run.summary["scale"] or 1.0
    k = match_rows(run.flag_times, clip.times)
    raw = np.where(clip.noisy_valid[..., None], clip.noisy, np.nan)[k] * scale
    flags = run.flags
    filtered = np.where((flags == "outlier")[..., None], np.nan, raw)   # what the length check saw
    return plot_effector_curves(png, run.flag_times, raw, flags != "outlier", run.flag_times, filtered,
                                flags != "length", run.effector_times, run.effectors,
                                truth=(clip.times, clip.clean))


# ---- report ------------------------------------------------------------------------------------

def _f(x, digits=1, pct=False):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "–"
    return f"{100 * x:.{digits}f} %" if pct else f"{x:.{digits}f}"


def targets(results: list[Result], clean: dict) -> list[tuple[str, bool, str]]:
    """(target, met, detail) for each of the issue's targets."""
    by = {}
    for r in results:
        by.setdefault(r.clip, {})[r.variant] = r
    out = []
    for variant, suffix, what in (("pipeline", "", ""),
                                  ("pipeline", TRUE_SCALE, ", all at the clean clip's scale (diagnosis)"),
                                  ("pipeline_live", "", ", live pipeline"),
                                  ("pipeline_live", TRUE_SCALE, ", live pipeline, all at the clean clip's scale "
                                                                "(diagnosis)")):
        rows, ok_all = [], True
        for c, v in by.items():
            if variant + suffix not in v:
                continue
            base = [v[m + suffix].eff_mm for m in BASELINES if m + suffix in v]
            best = min(base) if base else float("inf")
            ora = v["oracle" + suffix].eff_mm if "oracle" + suffix in v else float("nan")
            p = v[variant + suffix].eff_mm
            ok = p < best and p <= 1.1 * ora
            ok_all &= ok
            rows.append(f"{c} {p:.1f} mm vs best baseline {best:.1f}, oracle {ora:.1f}")
        if rows:
            out.append(("end-effector RMSE below every non-oracle baseline and within 1.1x of the oracle, every clip"
                        + what, ok_all, "; ".join(rows)))
    walks = [(c, v["pipeline"].angles["matched"]) for c, v in by.items() if c in WALKS and "pipeline" in v]
    out.append(("joint-angle RMSE < 3° on the walks (pose-matched)", all(a < 3.0 for _, a in walks),
                ", ".join(f"{c} {a:.2f}°" for c, a in walks)))
    walks_plain = [(c, v["pipeline"].angles["plain"]) for c, v in by.items() if c in WALKS and "pipeline" in v]
    out.append(("joint-angle RMSE < 3° on the walks (plain wrapped differences)", all(a < 3.0 for _, a in walks_plain),
                ", ".join(f"{c} {a:.2f}°" for c, a in walks_plain)))
    rec = [(c, v["pipeline"].recall, v["pipeline"].fp) for c, v in by.items() if "pipeline" in v]
    out.append(("outlier recall ≥ 99 % and false positives ≤ 1 % (offline pipeline)",
                all(r >= 0.99 and f <= 0.01 for _, r, f in rec),
                ", ".join(f"{c} {100 * r:.1f} % / {100 * f:.2f} %" for c, r, f in rec)))
    if clean:
        out.append(("clean clips: ≤ 1 % of limb-frames rejected by length or joint limits",
                    all(x["rejected_share"] <= 0.01 for x in clean.values()),
                    ", ".join(f"{c} {100 * x['rejected_share']:.2f} %" for c, x in clean.items())))
    return out


def format_section(results: list[Result], clean: dict, meta: dict) -> str:
    lines = [f"## {SECTION}", "",
             f"`python bench/accuracy.py --write` ({meta['date']}, {meta['machine']}; {meta['wall']:.0f} s). "
             "Every number comes from the files the real graph wrote (`launch.py` in a subprocess); the "
             "method and the metrics are described in bench/accuracy.py's docstring. Inputs: each clip "
             "corrupted once with a fixed seed (1000 + its index); the character fitted to the actor "
             f"(scale of the clean clip {meta['scales']}).", "",
             "Angle columns: *plain* = wrapped differences as they come; *pose* = each limb-frame compared in "
             "the representation nearer the truth ((θ1, θ2, θ3) and (θ1+180°, 180°−θ2, −θ3) are one pose); "
             "*off-sing.* = pose-matched, leaving out the limb-frames within ±3 frames of the model's singular "
             "instants (a truth angle stepping > 20° in one frame: θ1 spinning when a hand or foot passes under "
             "its base, the elbow or knee flipping side), with the share left out.", "",
             "| clip | variant | effectors RMSE (mm) | angles plain (°) | pose (°) | off-sing. (°) | left out | "
             "outlier recall | false pos. | frames covered |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in results:
        if r.variant.endswith(TRUE_SCALE):
            continue
        a = r.angles
        lines.append(f"| {r.clip} | {r.variant} | {_f(r.eff_mm)} | {_f(a['plain'], 2)} | {_f(a['matched'], 2)} | "
                     f"{_f(a['away'], 2)} | {_f(a['singular_share'], 0, True)} | {_f(r.recall, 1, True)} | "
                     f"{_f(r.fp, 2, True)} | {_f(r.covered, 1, True)} |")
    fixed = [r for r in results if r.variant.endswith(TRUE_SCALE)]
    if fixed:
        est = {(r.clip, r.variant): r for r in results}
        lines += ["", "Diagnosis: the same runs with the scaler given the clean clip's actor head height "
                  "(`scaler.actor_head_height`), so the scale is exactly right; the difference to the table above "
                  "is what the scale estimate adds.", "",
                  "| clip | variant | scale estimated above | effectors RMSE (mm) at the true scale | "
                  "angles pose (°) | off-sing. (°) |", "|---|---|---:|---:|---:|---:|"]
        for r in fixed:
            name = r.variant[:-len(TRUE_SCALE)]
            above = est.get((r.clip, name))
            sc = above.summary.get("scale") if above else None
            lines.append(f"| {r.clip} | {name} | {_f(sc, 4)} | {_f(r.eff_mm)} | {_f(r.angles['matched'], 2)} | "
                         f"{_f(r.angles['away'], 2)} |")
    budget = meta.get("budget") or {}
    if budget:
        lines += ["", "Diagnosis of the walks' joint-angle error (`angle_budget`: the offline stages in one process, "
                  "the same library calls as the graph's nodes): pose-matched RMSE as above, then with the feet, and "
                  "the head and the feet, put exactly in place of the fitted ones before the IK; and the limb-frames "
                  "on either side of the truth's own elbow/knee side flips (its pose stepping > 20° in one frame), "
                  "their share of all limb-frames and of the squared error, and the RMSE without them.", "",
                  "| clip | pipeline (°) | feet exact (°) | head and feet exact (°) | truth flips | on time in "
                  "the pipeline | flip frames | their share of the squared error | without them (°) | noise only, "
                  "5 other seeds (°) |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
        for c, b in budget.items():
            lines.append(f"| {c} | {_f(b['pipeline'], 2)} | {_f(b['feet exact'], 2)} | "
                         f"{_f(b['head and feet exact'], 2)} | {b['flips']} | {b['flips_on_time']} | "
                         f"{_f(b['flip_share'], 1, True)} | "
                         f"{_f(b['flip_error_share'], 0, True)} | {_f(b['without_flips'], 2)} | "
                         f"{', '.join(_f(x, 2) for x in b['noise_only_seeds'])} |")
    if clean:
        lines += ["", "The offline pipeline on the clean clips (the BVH as input):", "",
                  "| clip | frames | length rejections | joint-limit rejections (limb-frames) | share of limb-frames | "
                  "outlier flags | effectors RMSE (mm) | angles pose (°) | with 50 ms angle averaging: effectors (mm) | "
                  "angles pose (°) |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for c, x in clean.items():
            lines.append(f"| {c} | {x['frames']} | {x['length']} | {x['joint_limit']} | "
                         f"{_f(x['rejected_share'], 2, True)} | {x['outlier_flags']} | {_f(x['eff_mm'], 3)} | "
                         f"{_f(x['angles']['matched'], 3)} | {_f(x.get('avg50_eff_mm'))} | "
                         f"{_f(x.get('avg50_angles', {}).get('matched'), 2)} |")
    lines += ["", "Targets:", ""]
    for name, met, detail in targets(results, clean):
        lines.append(f"- {'**met**' if met else '**missed**'}: {name} ({detail})")
    lines += ["", meta.get("notes", "").strip(), ""]
    if meta.get("plot"):
        lines += [f"![raw, filtered, fitted and true curves of {PLOT_CLIP}]({meta['plot']})", ""]
    return "\n".join(lines)


NOTES = """
Why the numbers are what they are:
- End-effectors: FK(IK(p)) = p for a reachable p, so the pipeline's effector error is its spline
  fit's (GCV per effector: 5-10 % below the best fixed cut-off on these clips) plus the scale
  error times the distance from the origin (positions scale about the world origin, and a clip
  travels 3-5 m). At the true scale the pipeline beats every baseline and the oracle on every
  clip. With its own estimate (motion.scaling.estimate_actor_head_height on the outlier-filtered
  head) the offline scale is within 0.5 % of the clean clip's on every clip (second table); what
  it still adds is visible on 13_32, the jump (0.4 % low: 8.0 mm against 6.4 mm). The baselines'
  heads, with their outliers smoothed in rather than removed, mislead the same estimator more
  (hampel_butterworth 2 % low on 16_15).
- Joint angles: the model's IK is singular where a hand or foot passes under its limb base (θ1 is
  the azimuth of a nearly vertical limb and spins) and where the limb's plane turns through the
  frontal plane: there the elbow or knee flips side (medial to lateral) between one frame and the
  next, in the truth too, because a vertical-plane limb cannot keep a bent knee forward while the
  foot passes beside its hip. Which frame that flip falls on is set by the sign of a few
  millimetres (the foot's forward offset from the hip), so 5-15 mm of noise moves some flips by a
  frame, and each one moved costs ~70° on one limb-frame. The angle budget table shows it: 1-2 % of
  the limb-frames (the two beside each truth flip) carry half to four fifths of the squared error;
  without them the walks are at 1.8-2.5°; the pipeline puts 18 of the 34 truth flips on their
  frame; giving the IK the exact feet, or the exact head and feet, still leaves flips to chance
  (on the hands too); and the same noise with five other seeds (no outliers, no dropouts) gives
  3.4-4.2° on 07_03, 2.7-4.2° on 16_15 and 2.4-4.7° on xia_neutral_walk_01, a lottery of which
  flips land on their frame rather than a bias. That is the 15-DOF model (no torso rotation,
  bases at fixed offsets from the head), not the filter: the oracle's angles are worse than the
  pipeline's, and no smoothing decides a sign that the noise hides. *plain* is far above *pose* on
  07_03 because of its last 16 frames: the truth's right foot passes within millimetres of
  straight under the hip (its θ1 jumps 85° and back in two frames), the pipeline's θ1 turns the
  other way there and ends the clip in the other representation of the same poses.
- Clean clips: the only rejections are 4 frames of 16_36's right arm, where the run swings the hand
  across the chest: with the model's shoulder fixed beside the head (the actor's torso turns) the
  only elbow-forward pose points the upper arm 24° off straight medial, which the `human` limits
  take for the chest (0.5 % of the clip's limb-frames; the cone is 25°, see motion/limits.py). The
  outlier filter also flags 5 clean samples of the run (0.5 %: its fastest swings).
- Angle averaging: with the paper's coarser averaging (50 ms intervals, last columns of the clean
  table) the clean clips get centimetres of error: a box filter over fast swings, and averages
  across the flips above. The graph averages over one frame (`limits.interval_s` = 1/120 s) and the
  re-fit only fills the rejected angles.
- Live: one frame a message, each stage with its lag (outliers 5-16 frames, spline 0.25 s, limits
  0.2 s); the spline uses a fixed 6 Hz cut-off (GCV in every window is unstable). Its big misses
  are the scale again: the live scaler estimates from the first 2 s only (the clips last 1.5-4 s),
  and in 07_03 the actor is still speeding up then, the head about 3 cm lower than over the rest
  of the clip (estimate 1.6 % low, scale 1.7 % high); 13_32 jumps in its first 2 s. At the true
  scale the live graph's effectors are 5-12 % above the offline ones and within 1.1x of the
  oracle on every clip.
"""


def write_section(text: str, path: Path = results.RESULTS) -> None:
    """Replace (or append) this benchmark's section of RESULTS.md, leaving the other sections alone."""
    results.write_section(SECTION, text, path)

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clips", default=str(MOCAP), help="folder of BVH clips")
    ap.add_argument("--work", help="folder for inputs and outputs (default: a temporary one)")
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md and the plot")
    ap.add_argument("--quick", action="store_true", help="one short clip, pipeline + one baseline + oracle")
    ap.add_argument("--only", help="comma-separated clip names")
    ap.add_argument("--no-true-scale", action="store_true", help="skip the runs at the clean clip's scale")
    a = ap.parse_args(argv)
    clips = sorted(Path(a.clips).glob("*.bvh"))
    if not clips:
        print(f"no BVH clips in {a.clips}", file=sys.stderr)
        return 2
    variants = {"pipeline", "live", *BASELINES, "oracle", "clean"}
    if a.quick:
        clips = [min(clips, key=lambda p: p.stat().st_size)]
        variants = {"pipeline", "hampel_butterworth", "oracle"}
    true_scale = not (a.quick or a.no_true_scale)
    if a.only:
        clips = [c for c in clips if c.stem in a.only.split(",")]
    work = Path(a.work) if a.work else Path(tempfile.mkdtemp(prefix="accuracy-", dir="/tmp"))
    t0 = time.monotonic()
    results, clean, loaded = [], {}, {}
    for i, path in enumerate(sorted(Path(a.clips).glob("*.bvh"))):
        if path not in clips:
            continue
        res, cl, clip = bench_clip(path, i, work / path.stem, variants, true_scale)
        loaded[clip.name] = clip
        results += res
        if cl:
            clean[clip.name] = cl
        for r in res:
            print(f"{r.clip:24s} {r.variant:18s} eff {r.eff_mm:6.1f} mm  angles plain {r.angles['plain']:6.2f} "
                  f"pose {r.angles['matched']:6.2f} off-sing {r.angles['away']:5.2f}  "
                  f"recall {_f(r.recall, 1, True)} fp {_f(r.fp, 2, True)} covered {100 * r.covered:.1f} %  "
                  f"({r.wall_s:.1f} s)", flush=True)
        if cl:
            print(f"{clip.name:24s} clean: {cl['length']} length + {cl['joint_limit']} joint-limit limb-frames "
                  f"of {4 * cl['frames']} ({100 * cl['rejected_share']:.2f} %), {cl['outlier_flags']} outlier flags",
                  flush=True)
    meta = {"date": datetime.date.today().isoformat(), "machine": f"{platform.machine()}, {platform.python_version()}",
            "wall": time.monotonic() - t0, "notes": NOTES,
            "scales": ", ".join(f"{c.name} {c.scale:.4f}" for c in loaded.values())}
    if true_scale:
        meta["budget"] = {c.name: angle_budget(c) for c in loaded.values() if c.name in WALKS}
        for c, b in meta["budget"].items():
            print(f"{c:24s} angle budget: {b}", flush=True)
    for name, met, detail in targets(results, clean):
        print(f"{'MET   ' if met else 'MISSED'} {name}: {detail}")
    if a.write:
        if PLOT_CLIP in loaded and (work / PLOT_CLIP / "pipeline").is_dir():
            png = plot_clip(loaded[PLOT_CLIP], work / PLOT_CLIP, ROOT / "bench" / f"accuracy_{PLOT_CLIP}.png")
            meta["plot"] = png.name
        write_section(format_section(results, clean, meta))
        print(f"wrote the '{SECTION}' section of bench/RESULTS.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
