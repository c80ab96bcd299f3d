"""The live stages replayed on a logged live run (issue #28): where the live pose loses against the
truth, stage by stage, and the settings of the live spline and the live IK's hold.

A live run of graphs/live_pose.yaml (bench.live_truth.run_live_scored: the render's cam1 + cam2 played
as cameras, its topics recorded) gives each stage's logged input; one stage is then run again over it
frame by frame as the node does, and scored as bench/live_truth.py scores (bench.truth.point_scores:
the mean of the 13 joints' medians after the per-joint offset, the run's heading turned back; each
pass of the looped take at its own frames):
- the live spline on lengths/keypoints: the One Euro filter (motion.curves.filters.OneEuroFilter) over
  its grid, and the lagged spline (motion.curves.splines.LaggedSplineFitter, lag_frames x cut-off; the
  graph's with pass_short too),
  each by its error against the truth at the same instant and one frame earlier, and its jitter (RMS
  acceleration of the output minus the truth, m/s^2, consecutive frames);
- the live IK on spline/keypoints (motion.body.full.solve_live), by how long a frame without its
  hips holds the pelvis (max_hold_s; "unbounded": the previous message's, however old, as before
  issue #28's mend), against the share of frames with a pose;
- the live length stage on scaler/keypoints (`--lengths`): graphs/live_pose.yaml's length_check node run
  again over the logged messages one at a time (bus.harness.feed_edge, the node's own process), with
  and without facing_widths, then the graph's spline and IK (solve_live at max_hold_s 0.1) as above:
  the frames with a pose and the joints' error against the truth (mean of medians, largest p95).
Chosen on the walk (the tuning clip): run with --clip dance for the held-out figures.

    python bench/live_stages.py --work /tmp/live_stages [--clip walk] [--runs 0.2:2,1:10] [--reuse] [--lengths]
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results, truth  # noqa: E402
from bench.renders import RENDER  # noqa: E402
from motion.body.full import HUMANOID_JOINTS, JOINT_KEYPOINTS, full_body_fk, solve_live  # noqa: E402
from motion.body.model import rotation_about_y  # noqa: E402
from motion.curves.filters import OneEuroFilter  # noqa: E402
from motion.curves.splines import LaggedSplineFitter  # noqa: E402

ONE_EURO = [(mc, beta, 1.0) for mc in (1.0, 1.5, 2.0, 3.0, 4.0, 6.0) for beta in (0.5, 1.0, 2.0, 4.0, 8.0)]
SPLINE = [(lag, hz, False) for lag in (0, 1, 2, 3) for hz in (3.0, 4.5, 6.0)] + [(1, 4.5, True)]
HOLDS = (None, 0.0, 1 / 30, 2 / 30, 0.1, 0.2)


def run_points(t, pts, names, frames: int, passes: int, heading_deg: float) -> np.ndarray:
    """(passes * frames, 13, 3) truth.POINTS of a stage's frames (stamps t, points (N, K, 3) in `names`
    order, in the run's turned world) at their rows, turned back by the run's heading; NaN elsewhere."""
    out = np.full((passes * frames, len(truth.POINTS), 3), np.nan)
    rows = np.rint(np.asarray(t) * truth.FPS).astype(int)
    inside = (rows >= 0) & (rows < len(out))
    out[rows[inside]] = pts[inside][:, [names.index(p) for p in truth.POINTS]]
    return out @ rotation_about_y(heading_deg)


def mean_median(pts: np.ndarray, gt: np.ndarray, lag: int = 0) -> float:
    """The mean of the 13 joints' medians (mm, after the per-joint offset) against the truth `lag` frames earlier."""
    tiled = np.concatenate([gt] * (len(pts) // len(gt)))
    idx = np.arange(len(tiled))
    keep = (idx % len(gt)) >= lag
    g = tiled[np.where(keep, idx - lag, idx)]
    s = truth.point_scores(np.where(keep[:, None, None], pts, np.nan), g, truth.body_frames(g))
    return float(np.mean([v["median_offset"] for v in s.values() if v["median_offset"] is not None]))


def jitter(pts: np.ndarray, gt: np.ndarray) -> float:
    """RMS acceleration (m/s^2) of the output minus the truth over consecutive frames with both."""
    d = pts - np.concatenate([gt] * (len(pts) // len(gt)))
    acc = (d[2:] - 2 * d[1:-1] + d[:-2]) * truth.FPS ** 2
    return float(np.sqrt(np.nanmean(np.sum(acc ** 2, axis=-1))))


def posed(pts: np.ndarray) -> float:
    return float(np.isfinite(pts).all(-1).any(-1).mean())


def filtered(flt, t, pos, valid) -> np.ndarray:
    """A live filter (OneEuroFilter or LaggedSplineFitter) over the frames one by one, as the node runs it."""
    n, k, _ = pos.shape
    out = np.full((n, 3 * k), np.nan)
    row = {float(x): i for i, x in enumerate(t)}
    for i in range(n):
        x, ok = np.nan_to_num(pos[i]).reshape(-1), np.repeat(valid[i], 3)
        if isinstance(flt, OneEuroFilter):
            out[i] = flt.step(float(t[i]), x, ok)
            continue
        for ti, v, o in flt.push(float(t[i]), x, ok):
            out[row[ti]] = np.where(o, v, np.nan)
    if isinstance(flt, LaggedSplineFitter):
        for ti, v, o in flt.flush():
            out[row[ti]] = np.where(o, v, np.nan)
    return out.reshape(n, k, 3)


def ik_hold(t, pos, valid, body, names, hold) -> np.ndarray:
    """(N, 13, 3) the live IK's joints frame by frame (solve_live; hold None: the previous pose however old)."""
    pts = np.full((len(t), len(names), 3), np.nan)
    index = {JOINT_KEYPOINTS[j]: (k, names.index(JOINT_KEYPOINTS[j])) for k, j in enumerate(HUMANOID_JOINTS)
             if j in JOINT_KEYPOINTS}
    prev, seen = None, None
    for i in range(len(t)):
        prev, seen = solve_live(pos[i:i + 1], valid[i:i + 1], t[i:i + 1], body, names, prev,
                                t[i] if hold is None and prev is not None else seen,
                                1e9 if hold is None else hold)
        X = full_body_fk(prev.root_position, prev.rotations, body)[0]
        for j, n in index.values():
            if prev.valid[0, j]:
                pts[i, n] = X[j]
    return pts


def stage_grids(log: Path, summary: dict, gt: np.ndarray, passes: int) -> dict:
    heading = summary.get("heading_deg") or 0.0
    names, t, pos, valid, body = truth.logged_keypoints(log, "lengths/keypoints")
    place = lambda p: run_points(t, p, names, len(gt), passes, heading)   # noqa: E731
    raw = place(pos)
    spline = {"input (lengths)": {"now": mean_median(raw, gt), "earlier": mean_median(raw, gt, 1),
                                  "jitter": jitter(raw, gt), "posed": posed(raw)}}
    for mc, beta, dc in ONE_EURO:
        p = place(filtered(OneEuroFilter(mc, beta, dc), t, pos, valid))
        spline[f"one_euro {mc:g} Hz, beta {beta:g}"] = {"now": mean_median(p, gt), "earlier": mean_median(p, gt, 1),
                                                        "jitter": jitter(p, gt), "posed": posed(p)}
    for lag, hz, short in SPLINE:
        p = place(filtered(LaggedSplineFitter(0.0, 0.5, cutoff_hz=hz, lag_frames=lag, pass_short=short), t, pos, valid))
        spline[f"spline lag_frames {lag}, {hz:g} Hz" + (", pass_short" if short else "")] = {"now": mean_median(p, gt), "earlier": mean_median(p, gt, 1),
                                                         "jitter": jitter(p, gt), "posed": posed(p)}
    names, t, pos, valid, body = truth.logged_keypoints(log, "spline/keypoints")
    place = lambda p: run_points(t, p, names, len(gt), passes, heading)   # noqa: E731
    ik = {"input (spline)": {"now": mean_median(place(pos), gt), "posed": posed(place(pos))}}
    for hold in HOLDS:
        p = place(ik_hold(t, pos, valid, body, names, hold))
        ik["unbounded" if hold is None else f"{hold:.3f} s"] = {"now": mean_median(p, gt), "posed": posed(p)}
    return {"spline": spline, "ik": ik}


LIVE_GRAPH = ROOT / "graphs" / "live_pose.yaml"
LENGTHS = {"facing_widths off": {"facing_widths": False}, "facing_widths on": {"facing_widths": True}}


def scores(pts: np.ndarray, gt: np.ndarray) -> dict:
    """{now: mean of the joints' medians, p95: the largest joint p95 (mm, after the per-joint offset), posed}."""
    g = np.concatenate([gt] * (len(pts) // len(gt)))
    s = truth.point_scores(pts, g, truth.body_frames(g))
    return {"now": float(np.mean([v["median_offset"] for v in s.values() if v["median_offset"] is not None])),
            "p95": float(max(v["p95_offset"] for v in s.values() if v["p95_offset"] is not None)),
            "posed": posed(pts)}


def length_grid(log: Path, summary: dict, gt: np.ndarray, passes: int) -> dict:
    """The live length stage replayed on the run's scaler/keypoints (each LENGTHS setting), then the
    graph's live spline and IK: {setting: {lengths: scores, ik: scores}}."""
    from bus.graph import load_graph
    from bus.harness import feed_edge
    from motion.body.full import FullBody

    heading = summary.get("heading_deg") or 0.0
    msgs = truth._blocks(log, ["scaler/keypoints", "ik/body"])
    body = FullBody.from_dict(json.loads(msgs["ik/body"][0].body)["full_body"])
    spline = load_graph(LIVE_GRAPH).nodes["spline"].params
    out = {}
    for label, params in LENGTHS.items():
        run = feed_edge(LIVE_GRAPH, "lengths", {"keypoints": msgs["scaler/keypoints"]}, params=params, timeout_s=600)
        if run.returncode != 0:
            raise RuntimeError(f"length_check replay ({label}) failed: {run.log[-2000:]}")
        kp = run.outputs["keypoints"]
        names = list(kp[0].names)
        t = np.concatenate([m.stamps for m in kp])
        pos = np.concatenate([m.positions for m in kp]).astype(float)
        valid = np.concatenate([m.valid for m in kp]).astype(bool) & np.isfinite(pos).all(-1)
        pos[~valid] = np.nan
        place = lambda p: run_points(t, p, names, len(gt), passes, heading)   # noqa: E731
        fit = filtered(LaggedSplineFitter(0.0, 0.5, cutoff_hz=spline["cutoff_hz"], lag_frames=spline["lag_frames"],
                                          pass_short=spline["pass_short"]), t, pos, valid)
        fit_ok = np.isfinite(fit).all(-1)
        out[label] = {"lengths": scores(place(pos), gt),
                      "ik": scores(place(ik_hold(t, np.where(fit_ok[..., None], fit, np.nan), fit_ok, body, names, 0.1)), gt)}
    return out


def bench(clip: str, work: Path, runs, reuse: bool, lengths: bool = False) -> list[dict]:
    from bench.live_truth import run_live_scored

    gt = truth.load_truth(RENDER / clip)
    rows = []
    for speed, passes in runs:
        d = work / f"{clip}_live_{speed:g}"
        if not (reuse and (d / "live.mcap").exists()):
            run_live_scored(RENDER / clip, d, speed, passes)
        summary = json.loads((d / "out" / "summary.json").read_text())
        grids = ({"lengths": length_grid(d / "live.mcap", summary, gt, passes)} if lengths
                 else stage_grids(d / "live.mcap", summary, gt, passes))
        rows.append({"clip": clip, "speed": speed, "passes": passes, **grids})
    return rows


def format_rows(rows: list[dict], meta: dict) -> str:
    out = [f"`{meta['command']}` on {meta['date']}, {meta['machine']}; load average {meta['load']}.", ""]
    for r in rows:
        if "lengths" in r:
            out += [f"**{r['clip']}, live {r['speed']:g}x (looped {r['passes']}x): the live length stage replayed on "
                    "scaler/keypoints, then the graph's spline and IK** (mean of the joints' medians / the largest "
                    "p95, mm; share of frames given):", "",
                    "| length_check | lengths | posed | IK | posed |", "|---|---:|---:|---:|---:|"]
            for k, v in r["lengths"].items():
                a, b = v["lengths"], v["ik"]
                out.append(f"| {k} | {a['now']:.1f} / {a['p95']:.0f} | {a['posed']:.1%} | {b['now']:.1f} / {b['p95']:.0f} "
                           f"| {b['posed']:.1%} |")
            out.append("")
            continue
        out += [f"**{r['clip']}, live {r['speed']:g}x (looped {r['passes']}x): the live spline over lengths/keypoints** "
                "(mean of the joints' medians, mm, at the same instant / against the truth a frame earlier; jitter "
                "m/s^2; share of frames given):", "", "| filter | same instant | a frame earlier | jitter | given |",
                "|---|---:|---:|---:|---:|"]
        for k, v in sorted(r["spline"].items(), key=lambda kv: kv[1]["jitter"]):
            out.append(f"| {k} | {v['now']:.1f} | {v['earlier']:.1f} | {v['jitter']:.1f} | {v['posed']:.0%} |")
        out += ["", f"**{r['clip']}, live {r['speed']:g}x: the live IK over spline/keypoints, by max_hold_s** (mean "
                "of the joints' medians, mm; share of frames with a pose):", "", "| hold | IK | posed |", "|---|---:|---:|"]
        for k, v in r["ik"].items():
            out.append(f"| {k} | {v['now']:.1f} | {v['posed']:.1%} |")
        out.append("")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", required=True, help="folder for the live runs (kept: --reuse runs the grids again)")
    ap.add_argument("--clip", default="walk")
    ap.add_argument("--runs", default="0.2:2,1:10", help="speed:passes,... (bench/live_truth.py's)")
    ap.add_argument("--reuse", action="store_true", help="replay the runs already in --work")
    ap.add_argument("--json", help="keep the figures in this JSON file")
    ap.add_argument("--lengths", action="store_true", help="replay the length stage with and without facing_widths "
                                                           "instead of the spline and IK grids")
    a = ap.parse_args(argv)
    runs = [(float(s), int(p)) for s, p in (x.split(":") for x in a.runs.split(","))]
    meta = {"date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": results.machine("mediapipe 0.10.21"), "command": "python bench/live_stages.py " + " ".join(argv or sys.argv[1:]),
            "load": ", ".join(f"{x:.1f}" for x in os.getloadavg())}
    rows = bench(a.clip, Path(a.work), runs, a.reuse, a.lengths)
    if a.json:
        Path(a.json).write_text(json.dumps({"rows": rows, "meta": meta}, indent=1))
    print(format_rows(rows, meta))
    return 0


if __name__ == "__main__":
    sys.exit(main())
