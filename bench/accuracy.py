"""Benchmark of the motion pipeline's accuracy: the real positions graph on corrupted real mocap.

For each clip in ../shared/data/mocap/:
- truth: the clean end-effector tracks in the shared frame (motion.formats.bvh.clip_effector_tracks), the
  body fitted to the clip's own skeleton (motion.formats.bvh.fit_character_to_actor) and the joint angles
  of those tracks on that body by motion.body.ik.solve_ik;
- the body the pipeline works on: as a camera user has it, none given (`character: auto`, every
  shipped graph's default): the scaler estimates the actor's body from the noisy input itself
  (motion.body.actor). Every figure is with that estimate; the `@known actor` rows give the scaler the
  skeleton-fitted body instead (`scaler.actor`, a diagnosis: what the estimate costs);
- input: a noisy copy with a fixed seed (motion.curves.noise.corrupt_tracks: 5 mm noise across and
  15 mm along the depth of a camera in front, 2 % dropouts, 4 % gross outliers in bursts of
  1-4 frames displaced 15-40 cm), written as a positions CSV;
- runs, each `python launch.py GRAPH` in a subprocess (the real graph, its real processes):
  the pipeline offline (graphs/positions.yaml) and live (graphs/positions_live.yaml); the
  baselines as swapped-in nodes of the same graph (outlier_filter + spline_fitter replaced by a
  `smoother` node: none, hampel_butterworth = Pose2Sim's default, one_euro, kalman_rts); the
  oracle (the noisy CSV with the known outliers removed -> smoother butterworth 6 Hz); the
  same runs again with the actor known (`@known actor`); and the pipeline on the clean clip
  itself (the BVH) for the rejection rates of clean motion, with its own body estimated and
  retargeted onto characters/default.yaml (the scaler's default per-limb retarget).

Metrics, from the files the graph writes: end-effector RMSE (mm) of effectors.csv against the
scaled clean tracks; joint-angle RMSE (degrees, differences wrapped to ±180°) against the truth's
angles, plain, and pose-matched (a limb's (θ1, θ2, θ3) and (θ1+180°, 180°-θ2, -θ3) are the same
pose: each limb-frame is compared in the representation nearer the truth), and pose-matched
leaving out the limb-frames beside the truth's own elbow/knee side flips (motion.body.ik.
beside_side_flips: the two frames of each flip, issue #10's definition, the same as the default
run's summary); outlier recall and false-positive rate (flags.csv against the truth mask); frames
covered (input frames with all 15 joint values in joints.csv); the estimated body against the
skeleton-fitted one (per cent, each field); on the clean clips, limb-frames rejected by length or
joint limits (clamped ones are kept, counted apart).

Split: motion.body.actor's settings were chosen on TUNED_CLIPS (07_03, 16_36, 13_32); 16_15 and
xia_neutral_walk_01 were held out (HELD_OUT), and the targets say which clips met them in each.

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

from motion.body.actor import HELD_OUT_CLIPS, TUNED_CLIPS  # noqa: E402
from motion.body.model import EFFECTORS, Character  # noqa: E402
from motion.formats.bvh import clip_effector_tracks, fit_character_to_actor, parse_bvh  # noqa: E402
from motion.body.ik import SIDE_FLIP_STEP_DEG, beside_side_flips, pose_angle_difference, side_flips, solve_ik, wrap180  # noqa: E402,E501
from motion.curves.noise import corrupt_tracks  # noqa: E402
from motion.body.scaling import estimate_actor_head_height, head_height_scale  # noqa: E402
from motion.formats.tables import format_positions_csv, parse_joints_csv, parse_positions_csv  # noqa: E402
from bench import results  # noqa: E402

MOCAP = ROOT.parent / "shared" / "data" / "mocap"
SECTION = "Motion pipeline accuracy"
# Node types whose `character` parameter must name the same character.
CHARACTER_NODE_TYPES = ("scaler", "length_check", "ik_solver", "csv_sink", "renderer")
BASELINES = ("none", "hampel_butterworth", "one_euro", "kalman_rts")
WALKS = ("07_03", "16_15", "xia_neutral_walk_01")
PLOT_CLIP = "07_03"
KNOWN = "@known actor"
# motion.body.actor's settings were chosen on these clips; the others are held out (its docstring).
HELD_OUT = HELD_OUT_CLIPS
DEFAULT_CHARACTER = ROOT / "characters" / "default.yaml"
LENGTH_TARGET = 0.05    # each estimated body field within 5 % of the skeleton-fitted body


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


def launch_graph(graph_path, sets=(), extra=(), timeout_s: float = 1800.0) -> Launch:
    """`python launch.py GRAPH --no-progress --set S ... EXTRA...` in a subprocess."""
    cmd = [sys.executable, str(ROOT / "launch.py"), str(graph_path), "--no-progress"]
    for s in sets:
        cmd += ["--set", s]
    cmd += list(extra)
    started = time.time()
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout_s)
    return Launch(proc.returncode, proc.stderr, time.monotonic() - t0, started)


def launch(graph_path, source, out_dir, sets=(), timeout_s: float = 1800.0) -> Launch:
    """A positions graph: `launch.py GRAPH --set source.path=SOURCE --set sink.dir=OUT_DIR`."""
    return launch_graph(graph_path, [f"source.path={source}", f"sink.dir={out_dir}", *sets], timeout_s=timeout_s)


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
    noisy: np.ndarray = field(default=None)
    noisy_valid: np.ndarray = field(default=None)
    truth_outliers: np.ndarray = field(default=None)


def load_clip(path: Path, seed: int) -> Clip:
    tracks = clip_effector_tracks(parse_bvh(path.read_text(), str(path)), str(path))
    character = fit_character_to_actor(tracks)
    valid = np.isfinite(tracks.positions).all(axis=2)
    scale = head_height_scale(character.head_height, estimate_actor_head_height(tracks.positions, valid))
    clean = tracks.positions * scale
    truth = solve_ik(clean, valid, character).joints
    noisy, nvalid, outliers = corrupt_tracks(tracks.times, tracks.positions, seed)
    return Clip(path.stem, path, tracks.times, clean, character, truth, scale, noisy, nvalid, outliers)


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


def angle_errors(run: RunFiles, clip: Clip) -> dict:
    """Joint-angle RMSEs (degrees): plain wrapped, pose-matched, and pose-matched leaving out the
    limb-frames beside the truth's own side flips (``off_flips``, with ``flip_share`` left out)."""
    k = match_rows(run.joint_times, clip.times)
    ok = k >= 0
    got, ref = run.joints[ok], clip.truth_joints[k[ok]]
    plain = wrap180(got[:, 3:] - ref[:, 3:]).reshape(-1, 4, 3)
    matched = pose_angle_difference(got, ref).reshape(-1, 4, 3)
    away = ~beside_side_flips(clip.truth_joints)[k[ok]]

    def rms(x):
        x = x[np.isfinite(x)]
        return float(np.sqrt(np.mean(x ** 2))) if x.size else float("nan")

    return {"plain": rms(plain), "matched": rms(matched), "off_flips": rms(matched[away]),
            "flip_share": float(1.0 - away.mean())}


def body_errors(summary: dict, clip: Clip) -> dict:
    """The body the scaler estimated (summary.json's "actor") against the skeleton-fitted one:
    {field: relative error}; empty when the run did not estimate one."""
    actor = summary.get("actor")
    if not isinstance(actor, dict):
        return {}
    fitted = clip.character.to_dict()
    return {k: float(actor[k] / fitted[k] - 1.0) for k in fitted if k in actor}


def angle_budget(clip: Clip) -> dict:
    """Where the walks' joint-angle error comes from, with the offline stages in one process
    (bench/throughput.py's in_process, the library functions the graph's nodes call), the actor
    known (its skeleton-fitted body, as the `@known actor` rows): pose-matched RMSE of the
    pipeline, then with the feet, and the head and feet, put exactly in place of the fitted ones
    before the IK; and the share of the squared error carried by the limb-frames on either side
    of the truth's own elbow/knee side flips."""
    from bench.throughput import in_process

    graph = load_graph("positions.yaml")
    noisy = np.where(clip.noisy_valid[..., None], clip.noisy, np.nan)
    out = {}
    for name, given in (("pipeline", ()), ("feet exact", (3, 4)), ("head and feet exact", (0, 3, 4))):
        exact = None
        if given:
            exact = np.full_like(clip.clean, np.nan)
            exact[:, list(given)] = clip.clean[:, list(given)]
        joints, _, _, _ = in_process(clip.times, noisy, clip.noisy_valid, None, graph, exact=exact,
                                     actor=clip.character)
        d = pose_angle_difference(joints, clip.truth_joints).reshape(-1, 4, 3)
        out[name] = float(np.sqrt(np.nanmean(d ** 2)))
        if name == "pipeline":
            flip = side_flips(clip.truth_joints)
            beside = beside_side_flips(clip.truth_joints)    # the limb-frames on either side of a flip
            sq = np.nansum(d ** 2, axis=2)
            out["flip_share"] = float(beside.mean())
            out["flip_error_share"] = float(sq[beside].sum() / sq.sum())
            out["without_flips"] = float(np.sqrt(np.nanmean(d[~beside] ** 2)))
            # a flip is on time when the pipeline's pose matches the truth's on both of its frames
            f, limb = np.nonzero(flip)
            near = np.abs(d[..., 1:]).max(axis=2) < SIDE_FLIP_STEP_DEG
            out["flips"] = int(f.size)
            out["flips_on_time"] = int((near[f, limb] & near[f + 1, limb]).sum())
    # The same noise level (5 mm across, 15 mm along the depth) without dropouts or outliers, five
    # other seeds: how much of the figure is which frames the noise happens to put a flip on.
    spread = []
    for seed in range(5):
        noisy_only, valid, _ = corrupt_tracks(clip.times, clip.clean / clip.scale, 500 + seed,
                                              dropout_rate=0.0, outlier_rate=0.0)
        joints, _, _, _ = in_process(clip.times, noisy_only, valid, None, graph, actor=clip.character)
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
    body: dict = field(default_factory=dict)   # estimated body vs the skeleton-fitted one (relative)


def run_variant(name: str, graph: dict, source: Path, clip: Clip, work: Path, with_outliers: bool) -> Result:
    gpath = write_graph(graph, work / f"{name}.yaml")
    out = work / name
    res = launch(gpath, source, out)
    if res.returncode != 0:
        raise RuntimeError(f"{clip.name} {name}: launch.py exited {res.returncode}:\n{res.stderr[-3000:]}")
    run = read_run(out)
    rec, fp = outlier_scores(run, clip) if with_outliers else (None, None)
    return Result(clip.name, name, effector_rmse_mm(run, clip), angle_errors(run, clip), rec, fp,
                  coverage(run, clip), run.summary, res.wall_s, body_errors(run.summary, clip))


def _clean_run(clip: Clip, graph: dict, work: Path, name: str):
    gpath = write_graph(graph, work / f"{name}.yaml")
    res = launch(gpath, clip.path, work / name)
    if res.returncode != 0:
        raise RuntimeError(f"{clip.name} {name}: launch.py exited {res.returncode}:\n{res.stderr[-3000:]}")
    run = read_run(work / name)
    s = run.summary
    return run, {"length": s["rejected"]["length"], "joint_limit": s["rejected"]["joint_limit"],
                 "clamped": s.get("clamped", 0), "rejected_share": limb_rejected_share(s)}


def limb_rejected_share(summary: dict) -> float:
    """The share of a run's limb-frames the length check or the joint limits rejected (summary.json)."""
    rejected = summary["rejected"]["length"] + summary["rejected"]["joint_limit"]
    return rejected / (4 * summary["frames_in"])


def clean_rejections(clip: Clip, graph: dict, work: Path) -> dict:
    """The offline pipeline on the clean BVH itself (its body estimated from it): limb-frames
    rejected (clamped ones counted apart), outliers flagged; the same retargeted onto
    characters/default.yaml; and with the paper's coarser angle averaging."""
    run, out = _clean_run(clip, graph, work, "clean")
    s = run.summary
    out.update({"frames": s["frames_in"], "outlier_flags": s["rejected"]["outlier"], "scale": s["scale"],
                "eff_mm": effector_rmse_mm(run, clip), "angles": angle_errors(run, clip),
                "body": body_errors(s, clip)})
    _, ret = _clean_run(clip, with_character(graph, DEFAULT_CHARACTER), work, "clean_default_character")
    out["default_character"] = ret
    # the same with the paper's coarser angle averaging (50 ms intervals), to show what it costs
    run, _ = _clean_run(clip, with_params(graph, "limits", interval_s=0.05), work, "clean_avg50")
    out["avg50_eff_mm"], out["avg50_angles"] = effector_rmse_mm(run, clip), angle_errors(run, clip)
    return out


def bench_clip(path: Path, index: int, work: Path, variants, known: bool = True) -> tuple[list[Result], dict, Clip]:
    """Every variant on one clip, the body estimated from the input (`character: auto`); with
    known, each also with the scaler given the skeleton-fitted body (suffix `@known actor`)."""
    clip = load_clip(path, seed=1000 + index)
    files = write_inputs(clip, work)
    base = load_graph("positions.yaml")
    live = load_graph("positions_live.yaml")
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
        if known:
            fixed = with_params(graph, "scaler", actor=str(files["character"]))
            results.append(run_variant(name + KNOWN, fixed, source, clip, work, outliers))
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


def _by_split(values: dict, fmt) -> str:
    """'tuned: a, b; held out: c' from {clip: value} (motion.body.actor's split)."""
    parts = []
    for label, names in (("tuned", TUNED_CLIPS), ("held out", HELD_OUT)):
        got = [fmt(c, v) for c, v in values.items() if c in names]
        if got:
            parts.append(f"{label}: " + ", ".join(got))
    other = [fmt(c, v) for c, v in values.items() if c not in TUNED_CLIPS + HELD_OUT]
    if other:
        parts.append("other: " + ", ".join(other))
    return "; ".join(parts)


def _met(ok: dict) -> str:
    """' (tuned met, held out missed)' from {clip: bool}."""
    bits = []
    for label, names in (("tuned", TUNED_CLIPS), ("held out", HELD_OUT)):
        got = [v for c, v in ok.items() if c in names]
        if got:
            bits.append(f"{label} {'met' if all(got) else 'missed'}")
    return f" ({', '.join(bits)})" if bits else ""


def targets(results: list[Result], clean: dict) -> list[tuple[str, bool, str]]:
    """(target, met, detail) for each of issue #10's targets (and the walks' angle target)."""
    by = {}
    for r in results:
        by.setdefault(r.clip, {})[r.variant] = r
    out = []
    for variant, suffix, what in (("pipeline", "", ""), ("pipeline", KNOWN, ", the actor known (diagnosis)"),
                                  ("pipeline_live", "", ", live pipeline"),
                                  ("pipeline_live", KNOWN, ", live pipeline, the actor known (diagnosis)")):
        detail, ok = {}, {}
        for c, v in by.items():
            if variant + suffix not in v:
                continue
            base = [v[m + suffix].eff_mm for m in BASELINES if m + suffix in v]
            best = min(base) if base else float("inf")
            ora = v["oracle" + suffix].eff_mm if "oracle" + suffix in v else float("nan")
            r = v[variant + suffix]
            ok[c] = r.eff_mm < best and r.eff_mm <= 1.1 * ora and r.covered >= 0.95
            detail[c] = f"{r.eff_mm:.1f} mm vs best baseline {best:.1f}, oracle {ora:.1f}, {100 * r.covered:.1f} % covered"
        if ok:
            out.append(("noisy input: end-effector RMSE below every non-oracle baseline, ≤ 1.1x the oracle, ≥ 95 % "
                        "of frames covered, every clip" + what + _met(ok), all(ok.values()),
                        _by_split(detail, lambda c, d: f"{c} {d}")))
    for suffix, what in (("", ""), (KNOWN, ", the actor known (diagnosis)")):
        walks = {c: v["pipeline" + suffix].angles["off_flips"] for c, v in by.items()
                 if c in WALKS and "pipeline" + suffix in v}
        if walks:
            ok = {c: a < 3.0 for c, a in walks.items()}
            out.append(("joint-angle RMSE < 3° on the walks (pose-matched, without the limb-frames beside the "
                        "truth's side flips)" + what + _met(ok), all(ok.values()),
                        _by_split(walks, lambda c, a: f"{c} {a:.2f}°")))
    bodies = {c: v["pipeline"].body for c, v in by.items() if "pipeline" in v and v["pipeline"].body}
    if bodies:
        worst = {c: max(b.items(), key=lambda kv: abs(kv[1])) for c, b in bodies.items()}
        ok = {c: abs(w[1]) <= LENGTH_TARGET for c, w in worst.items()}
        out.append(("each estimated body length within 5 % of the skeleton-fitted body (from the noisy input)"
                    + _met(ok), all(ok.values()),
                    _by_split(worst, lambda c, w: f"{c} worst {w[0]} {100 * w[1]:+.1f} %")))
    rec = {c: (v["pipeline"].recall, v["pipeline"].fp) for c, v in by.items() if "pipeline" in v}
    if rec:
        ok = {c: r >= 0.99 and f <= 0.01 for c, (r, f) in rec.items()}
        out.append(("outlier recall ≥ 99 % and false positives ≤ 1 % (offline pipeline)" + _met(ok), all(ok.values()),
                    _by_split(rec, lambda c, rf: f"{c} {100 * rf[0]:.1f} % / {100 * rf[1]:.2f} %")))
    if clean:
        ok = {c: x["rejected_share"] <= 0.01 for c, x in clean.items()}
        out.append(("clean clips: ≤ 1 % of limb-frames rejected by length or joint limits (clamped ones are not "
                    "rejected)" + _met(ok), all(ok.values()),
                    _by_split(clean, lambda c, x: f"{c} {100 * x['rejected_share']:.2f} % ({x['clamped']} clamped)")))
        ok = {c: x["default_character"]["rejected_share"] <= 0.01 for c, x in clean.items()}
        out.append(("clean clips retargeted onto characters/default.yaml: ≤ 1 % rejected" + _met(ok), all(ok.values()),
                    _by_split(clean, lambda c, x: f"{c} {100 * x['default_character']['rejected_share']:.2f} %")))
    return out


def format_section(results: list[Result], clean: dict, meta: dict) -> str:
    lines = [f"## {SECTION}", "",
             f"`python bench/accuracy.py --write` ({meta['date']}, {meta['machine']}; {meta['wall']:.0f} s). "
             "Every number comes from the files the real graph wrote (`launch.py` in a subprocess); the "
             "method and the metrics are described in bench/accuracy.py's docstring. Inputs: each clip "
             "corrupted once with a fixed seed (1000 + its index). The body: estimated by the scaler from the "
             "noisy input itself (`character: auto`); `@known actor` rows give it the body fitted to the clip's own "
             f"skeleton. Split: motion.body.actor's settings were chosen on {', '.join(TUNED_CLIPS)}; "
             f"{', '.join(HELD_OUT)} are held out. The four CMU clips (07_03, 13_32, 16_15, 16_36, cgspeed's "
             "Daz conversions) are one body: every subject was put on one Daz figure, so 16_15 is a held-out "
             "motion, not a held-out body; xia_neutral_walk_01 is the only other skeleton.", "",
             "Angle columns: *plain* = wrapped differences as they come; *pose* = each limb-frame compared in "
             "the representation nearer the truth ((θ1, θ2, θ3) and (θ1+180°, 180°−θ2, −θ3) are one pose); "
             "*off flips* = pose-matched, leaving out the limb-frames beside the truth's own elbow/knee side flips "
             "(the two frames of each), with the share left out. *body* = the estimated body's largest error "
             "against the skeleton-fitted one.", "",
             "| clip | variant | effectors RMSE (mm) | angles plain (°) | pose (°) | off flips (°) | left out | "
             "outlier recall | false pos. | frames covered | body |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in results:
        if r.variant.endswith(KNOWN):
            continue
        a = r.angles
        worst = max(r.body.items(), key=lambda kv: abs(kv[1])) if r.body else None
        lines.append(f"| {r.clip} | {r.variant} | {_f(r.eff_mm)} | {_f(a['plain'], 2)} | {_f(a['matched'], 2)} | "
                     f"{_f(a['off_flips'], 2)} | {_f(a['flip_share'], 1, True)} | {_f(r.recall, 1, True)} | "
                     f"{_f(r.fp, 2, True)} | {_f(r.covered, 1, True)} | "
                     f"{f'{worst[0]} {100 * worst[1]:+.1f} %' if worst else '–'} |")
    known = [r for r in results if r.variant.endswith(KNOWN)]
    if known:
        lines += ["", "The same runs with the actor known (`scaler.actor` = the skeleton-fitted body): what the body "
                  "estimate costs.", "",
                  "| clip | variant | effectors RMSE (mm) | angles pose (°) | off flips (°) | frames covered |",
                  "|---|---|---:|---:|---:|---:|"]
        for r in known:
            lines.append(f"| {r.clip} | {r.variant[:-len(KNOWN)]} | {_f(r.eff_mm)} | {_f(r.angles['matched'], 2)} | "
                         f"{_f(r.angles['off_flips'], 2)} | {_f(r.covered, 1, True)} |")
    bodies = [r for r in results if r.variant == "pipeline" and r.body]
    if bodies:
        fields = list(bodies[0].body)
        lines += ["", "The body estimated from the noisy input (the offline pipeline's summary.json `actor`) against "
                  "the body fitted to the clip's skeleton, per cent:", "",
                  "| clip | " + " | ".join(fields) + " |", "|---|" + "---:|" * len(fields)]
        for r in bodies:
            lines.append(f"| {r.clip}{' (held out)' if r.clip in HELD_OUT else ''} | "
                         + " | ".join(f"{100 * r.body[k]:+.1f}" for k in fields) + " |")
    budget = meta.get("budget") or {}
    if budget:
        lines += ["", "Diagnosis of the walks' joint-angle error (`angle_budget`: the offline stages in one process, "
                  "the same library calls as the graph's nodes, the actor known): pose-matched RMSE, then with the "
                  "feet, and the head and the feet, put exactly in place of the fitted ones before the IK; and the "
                  "limb-frames on either side of the truth's own elbow/knee side flips, their share of all "
                  "limb-frames and of the squared error, and the RMSE without them.", "",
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
        lines += ["", "The offline pipeline on the clean clips (the BVH as input, its body estimated from it):", "",
                  "| clip | frames | length rejections | joint-limit rejections (limb-frames) | clamped | share "
                  "rejected | on characters/default.yaml: share rejected | outlier flags | effectors RMSE (mm) | "
                  "angles pose (°) | with 50 ms angle averaging: effectors (mm) | angles pose (°) |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for c, x in clean.items():
            lines.append(f"| {c} | {x['frames']} | {x['length']} | {x['joint_limit']} | {x['clamped']} | "
                         f"{_f(x['rejected_share'], 2, True)} | {_f(x['default_character']['rejected_share'], 2, True)} | "
                         f"{x['outlier_flags']} | {_f(x['eff_mm'], 3)} | "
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
- The body. Every main-table figure is with the body the scaler estimates from the noisy input
  (motion.body.actor): head height and limb reach are measured, the base offsets from the head and the
  splits of each limb (upper arm : forearm, thigh : shin) are anthropometric ratios (five tracks
  carry no elbow, knee, shoulder or hip). End-effectors do not depend on the body much (FK(IK(p))
  = p for a reachable p): their error is the spline fit's plus the length check's. Joint angles
  do: they are the angles of the estimated body, compared with the truth's angles on the
  skeleton-fitted body, and a nearly straight knee's angle moves by several degrees per
  centimetre of thigh or shin (the `@known actor` rows show the angles without that).
- Joint angles and side flips: the model's limb is a vertical plane through its base and its
  end-effector; where that plane turns through the frontal plane (a foot passing beside its hip,
  a hand beside its shoulder) the elbow or knee flips side between one frame and the next, in the
  truth too. Which frame the flip falls on is set by the sign of a few millimetres, so noise moves
  some flips by a frame, and each one moved costs ~70° on one limb-frame: *off flips* leaves out
  the two limb-frames beside each truth flip (issue #10's definition); the angle budget table
  shows their share of the squared error.
- Angle averaging: with the paper's coarser averaging (50 ms intervals, last columns of the clean
  table) the clean clips get centimetres of error: a box filter over fast swings, and averages
  across the flips above. The graph averages over one frame (`limits.interval_s` = 1/120 s) and the
  re-fit only fills the rejected angles.
- Live: one frame a message, each stage with its lag (outliers 5-16 frames, spline 0.25 s, limits
  0.2 s); the spline uses a fixed 6 Hz cut-off (GCV in every window is unstable), and the body is
  estimated from the first 2 s (`scaler.warmup_s`) and then fixed for the take.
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
    ap.add_argument("--no-known-actor", action="store_true", help="skip the runs with the actor's body given")
    a = ap.parse_args(argv)
    clips = sorted(Path(a.clips).glob("*.bvh"))
    if not clips:
        print(f"no BVH clips in {a.clips}", file=sys.stderr)
        return 2
    variants = {"pipeline", "live", *BASELINES, "oracle", "clean"}
    if a.quick:
        clips = [min(clips, key=lambda p: p.stat().st_size)]
        variants = {"pipeline", "hampel_butterworth", "oracle"}
    known = not (a.quick or a.no_known_actor)
    if a.only:
        clips = [c for c in clips if c.stem in a.only.split(",")]
    work = Path(a.work) if a.work else Path(tempfile.mkdtemp(prefix="accuracy-", dir="/tmp"))
    t0 = time.monotonic()
    results, clean, loaded = [], {}, {}
    for i, path in enumerate(sorted(Path(a.clips).glob("*.bvh"))):
        if path not in clips:
            continue
        res, cl, clip = bench_clip(path, i, work / path.stem, variants, known)
        loaded[clip.name] = clip
        results += res
        if cl:
            clean[clip.name] = cl
        for r in res:
            print(f"{r.clip:24s} {r.variant:18s} eff {r.eff_mm:6.1f} mm  angles plain {r.angles['plain']:6.2f} "
                  f"pose {r.angles['matched']:6.2f} off flips {r.angles['off_flips']:5.2f}  "
                  f"recall {_f(r.recall, 1, True)} fp {_f(r.fp, 2, True)} covered {100 * r.covered:.1f} %  "
                  f"({r.wall_s:.1f} s)", flush=True)
        if cl:
            print(f"{clip.name:24s} clean: {cl['length']} length + {cl['joint_limit']} joint-limit limb-frames "
                  f"of {4 * cl['frames']} ({100 * cl['rejected_share']:.2f} %), {cl['clamped']} clamped, "
                  f"{cl['outlier_flags']} outlier flags; on characters/default.yaml "
                  f"{100 * cl['default_character']['rejected_share']:.2f} % rejected", flush=True)
    meta = {"date": datetime.date.today().isoformat(), "machine": f"{platform.machine()}, {platform.python_version()}",
            "wall": time.monotonic() - t0, "notes": NOTES,
            }
    if known:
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
