"""The live pose against the truth (issue #28): graphs/live_pose.yaml with the renders' two videos
played as cameras, its poses (limits/body: what vmc_sender sends) scored against the renders' exact
joints with bench/truth.py's scoring, beside the offline graph's (graphs/video.yaml, bench.truth.run_pair)
on the same pair.

The live graph as it ships (csv_sink in the renderer's place: bench.live.live_graph), the true
calibration (../shared/data/render/<clip>/calib.yaml), cam1 + cam2 (the live graph's pair, 75 degrees
apart), each clip:
- at capture.speed=1, looped 10 times (capture.loop: 40 s, so that the detectors' start and the live
  warm-ups fall in the first passes, as in a camera's first seconds): the detectors drop the frames
  they cannot take in real time (`mode: latest`) on this loaded 2-core machine; the share of the
  10 x 120 frames with a pose is reported and those frames are scored against the truth repeated
  (each pass at its own frames): what a live user gets here. The loop's seam (the take's last frame
  followed by its first) is scored with the rest: the live filters meet a jump no camera gives;
- at capture.speed=SLOW (the same stamps, 1/SLOW times as far apart in wall time), looped twice:
  the detectors take nearly every frame once started, so what is measured is the live stages (the live outlier filter,
  the scaler's 2 s warm-up, the live spline, the live IK and limit stage), not the CPU.
Scores (bench.truth.point_scores): per joint, the median and p95 distance (mm) after one constant
offset per joint in the body's frame, over the frames the run gives the joint; the offline run's
over all its frames and over the live run's frames only (the same frames). Ratio: live / offline
(the issue's target: within 1.5x). Nothing is tuned here; the live graph's settings were chosen on
the walk (bench/RESULTS.md "Live filter", "Live outlier stage", "Live limit stage"), the dance is held out.

`--graphs live_pose,live_fast --runs 1:10`: those graphs run one after the other at each speed (the
same offline run beside them), their rows named by the graph. Speed 0 (`--runs 0:2`): every frame
through every live stage flat out (bench.live.live_graph's detectors_reliable; no capture clock, so
nothing is dropped or skipped): the live stages' logic on every frame, whatever the machine's load.

    python bench/live_truth.py --json live_truth.json     # runs, prints the tables
    python bench/live_truth.py --from-json live_truth.json
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results, truth  # noqa: E402
from bench.live import (REPORT_SECTION, _num, designed_lag_s, format_looped, format_soak, run_live,  # noqa: E402
                        soak_bins, soak_verdict)
from bench.renders import RENDER  # noqa: E402
from motion.body.model import rotation_about_y  # noqa: E402

PAIR = ("cam1", "cam2")
SLOW = 0.2          # the stages, not the CPU: a 6 fps camera
# (speed, passes): the 4 s take looped (capture.loop), long enough that the detectors' start and the
# live warm-ups (10-40 s on this loaded machine, frames dropped meanwhile, as in a camera's first
# seconds) leave passes to score: 10 in real time (40 s), twice slowed down (40 s of wall time)
RUNS = ((1.0, 10), (SLOW, 2))
SEAM_FRAMES = 15    # scored again without each pass's first 0.5 s: the filters' transient after the loop's seam
TARGET_RATIO = 1.5
LIVE_TOPIC = "limits/body"


class _Shifted:
    """A logged message with its stamps moved back by `dt` (a looped take's pass at its own frames)."""

    def __init__(self, msg, dt: float):
        self._msg, self.stamps = msg, np.asarray(msg.stamps, np.float64) - dt

    def __getattr__(self, name):
        return getattr(self._msg, name)


def stage_points(msgs, name: str, topic: str, summary: dict, frames: int, passes: int = 1) -> np.ndarray:
    """(passes * frames, P, 3) one stage's points as bench.truth.score_run reads them (a body topic by
    forward kinematics: bench.truth.body_points; a keypoint topic: bench.truth.stage_points; the later
    stages, bench.truth.TURNED, turned back by the run's heading and scale); NaN where the run has none.
    A take looped `passes` times (capture.loop: the stamps go on, a pass every frames / FPS s): each
    pass's points at its own frames, one after the other."""
    period = frames / truth.FPS
    out = []
    for k in range(passes):
        shifted = [_Shifted(m, k * period) for m in msgs]
        out.append(truth.body_points(shifted, frames) if topic.endswith("/body")
                   else truth.stage_points(shifted, frames, len(truth.POINTS))[0])
    pts = np.concatenate(out)
    if name in truth.TURNED:
        pts = (pts / (summary.get("scale") or 1.0)) @ rotation_about_y(summary.get("heading_deg") or 0.0)
    return pts


def live_points(log: Path, summary: dict, frames: int, passes: int = 1) -> np.ndarray:
    """(passes * frames, 13, 3) the run's joints of LIVE_TOPIC (limits/body: what vmc sends), `stage_points`."""
    return stage_points(truth._blocks(log, [LIVE_TOPIC])[LIVE_TOPIC], "limits", LIVE_TOPIC, summary, frames, passes)


def stage_budget(log: Path, summary: dict, truth_xyz: np.ndarray, passes: int) -> dict:
    """{stage: point_scores} of every stage's output (bench.truth.FULL_STAGES), as bench.truth.score_run's budget."""
    topics = [t for _, t in truth.FULL_STAGES]
    blocks = truth._blocks(log, topics)
    tiled = np.concatenate([truth_xyz] * passes)
    return {name: truth.point_scores(stage_points(blocks[topic], name, topic, summary, len(truth_xyz), passes),
                                     tiled, truth.body_frames(tiled))
            for name, topic in truth.FULL_STAGES}


LAGS = (0, 1, 2, 3, 4)   # frames: the run scored against the truth this many frames earlier


def lagged_scores(pts: np.ndarray, gt: np.ndarray) -> dict:
    """{lag: mean of the 13 joints' medians after the per-joint offset (mm)} of `pts` (passes x T frames)
    against the truth `lag` frames earlier (each pass's first `lag` frames left out): where a causal
    filter's output trails the truth, the error is least at its lag."""
    tiled = np.concatenate([gt] * (len(pts) // len(gt)))
    idx = np.arange(len(tiled))
    out = {}
    for lag in LAGS:
        keep = (idx % len(gt)) >= lag
        p = np.where(keep[:, None, None], pts, np.nan)
        g = tiled[np.where(keep, idx - lag, idx)]
        out[str(lag)] = _mean_median(truth.point_scores(p, g, truth.body_frames(g)))
    return out


def run_live_scored(clip_dir: Path, work: Path, speed: float, passes: int, graph: str = "live_pose") -> dict:
    """One live run of the clip's PAIR at `speed`, looped `passes` times (capture.loop), its poses
    scored against the truth (the truth repeated with the passes)."""
    work.mkdir(parents=True)
    log = work / "live.mcap"
    gt = truth.load_truth(clip_dir)
    loop = ("--set", "capture.loop=true", "--set", f"capture.max_frames={passes * len(gt)}") if passes > 1 else ()
    # speed 0: every frame through every stage as fast as they go (no capture clock: nothing dropped or
    # skipped), the live stages' logic alone, whatever the machine's load
    code, text, out = run_live(work, clip_dir / "videos" / f"{PAIR[0]}.mp4", clip_dir / "videos" / f"{PAIR[1]}.mp4",
                               clip_dir / "calib.yaml", PAIR, 9,   # vmc to the discard port: nobody listens
                               ("--set", f"capture.speed={speed:g}", *loop, "--record", str(log), "--topics",
                                ",".join(t for _, t in truth.FULL_STAGES)), graph=graph,
                               detectors_reliable=speed == 0)
    tiled = np.concatenate([gt] * passes)
    if code not in (0, 3) or not (out / "summary.json").exists() or not log.exists():
        # a run that failed is reported with its first error, not scored (nothing to score)
        errors = [line for line in text.splitlines() if " ERROR " in line or "Error" in line]
        return {"speed": speed, "passes": passes, "exit": code, "points": np.full(tiled.shape, np.nan), "posed": 0.0,
                "posed_last_pass": 0.0, "scores": None, "live": None, "error": errors[0] if errors else text[-300:]}
    summary = json.loads((out / "summary.json").read_text())
    pts = live_points(log, summary, len(gt), passes)
    posed = np.isfinite(pts).all(-1).any(-1)
    last = posed[-len(gt):]
    # away from the loop's seam: each pass's first SEAM_FRAMES left out (the jump from the take's end to its start)
    seam = (np.arange(len(tiled)) % len(gt)) < SEAM_FRAMES
    off_seam = np.where(seam[:, None, None], np.nan, pts)
    return {"speed": speed, "passes": passes, "exit": code, "points": pts, "posed": float(posed.mean()),
            "posed_last_pass": float(last.mean()),
            "scores": truth.point_scores(pts, tiled, truth.body_frames(tiled)),
            "scores_off_seam": truth.point_scores(off_seam, tiled, truth.body_frames(tiled)),
            "budget": stage_budget(log, summary, gt, passes), "by_lag": lagged_scores(pts, gt),
            "live": summary.get("live"),
            "scale": summary.get("scale"), "heading_deg": summary.get("heading_deg")}


def offline_scored(clip_dir: Path, work: Path, masks: dict) -> dict:
    """graphs/video.yaml on PAIR as bench/truth.py runs it (bench.truth.run_pair): its limits stage and
    BVH scored over every frame, and its limits stage over each live run's frames (`masks`: {speed:
    (passes * T,) frames with a live pose; the offline take repeated with the passes})."""
    work.mkdir(parents=True, exist_ok=True)
    row = truth.run_pair(clip_dir, PAIR, "video", work)
    gt = truth.load_truth(clip_dir)
    tag = f"{clip_dir.name}_{PAIR[0]}_{PAIR[1]}_video"
    summary = json.loads((work / tag / "summary.json").read_text())
    pts = live_points(work / f"{tag}.mcap", summary, len(gt))     # the same topic and turn, offline
    same = {}
    for speed, mask in masks.items():
        passes = len(mask) // len(gt)
        tiled, p = np.concatenate([gt] * passes), np.concatenate([pts] * passes)
        p = np.where(np.asarray(mask)[:, None, None], p, np.nan)
        same[str(speed)] = truth.point_scores(p, tiled, truth.body_frames(tiled))
    return {"limits": row["budget"]["limits"], "bvh": row["budget"]["bvh"], "same_frames": same,
            "by_lag": lagged_scores(pts, gt),
            "budget": row["budget"], "scale": summary.get("scale"), "heading_deg": summary.get("heading_deg"),
            "posed": float(np.isfinite(pts).all(-1).any(-1).mean()), "status": row["status"]}


def bench(render: Path, work: Path, clips=("walk", "dance"), runs=RUNS, graphs=("live_pose",)) -> list[dict]:
    rows = []
    for clip in clips:
        clip_dir = render / clip
        lives = {}
        for speed, passes in runs:
            for g in graphs:
                key = str(speed) if len(graphs) == 1 else f"{g}:{speed:g}"   # offline's same_frames key
                lv = run_live_scored(clip_dir, work / f"{clip}_{g}_{speed:g}", speed, passes, g)
                lives[key] = {**lv, "key": key, **({"graph": g} if len(graphs) > 1 else {})}
                print(f"{clip} {g} {speed:g}x: {lv['posed']:.0%} of frames posed, live {lv.get('live')}",
                      file=sys.stderr, flush=True)
        masks = {s: np.isfinite(v["points"]).all(-1).any(-1) for s, v in lives.items()}
        off = offline_scored(clip_dir, work / f"{clip}_offline", masks)
        rows.append({"clip": clip, "pair": list(PAIR), "offline": off,
                     "live": [{k: v for k, v in lv.items() if k != "points"} for lv in lives.values()]})
    return rows


def ratios(live: dict, offline: dict) -> dict:
    """{joint: (median ratio, p95 ratio)} live / offline after the per-joint offset (None where either is missing)."""
    out = {}
    for j, v in live.items():
        o = offline.get(j) or {}
        out[j] = tuple(None if v[k] is None or not o.get(k) else v[k] / o[k] for k in ("median_offset", "p95_offset"))
    return out


def _label(lv: dict) -> str:
    """A live run's name in the tables: its speed, and its graph where several were run."""
    return (f"{lv['graph']} " if lv.get("graph") else "live ") + (f"{lv['speed']:g}x" if lv["speed"] else "every frame")


def _f(x, digits=0) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def format_tables(rows: list[dict], meta: dict) -> str:
    joints = truth.POINTS
    lines = ["### The live pose against the truth", "",
             f"`{meta['command']}` on {meta['date']}, {meta['machine']}; load average {meta['load']} at the start. "
             "graphs/live_pose.yaml as it ships (csv_sink in the renderer's place), the renders' cam1 + cam2 played as "
             "cameras, the true calibration; its poses (limits/body, what vmc sends) scored with bench/truth.py's "
             "scoring (per joint, after one constant offset per joint in the body's frame; the module's docstring: "
             "bench/live_truth.py) beside graphs/video.yaml's limits stage on the same pair (bench.truth.run_pair). "
             "*1x*: capture.speed=1 and the take looped 10 times (capture.loop: 40 s, the detectors' start and the live "
             "warm-ups in the first pass; each pass scored at its own frames, the loop's seam with them), the detectors "
             "dropping what they cannot take in real time on this loaded machine (the CPU is measured); "
             f"*{SLOW:g}x*: capture.speed={SLOW:g}, looped twice, nearly every frame taken once the detectors run (the live stages are "
             "measured). Settings chosen on the walk (earlier sections); the dance held out; nothing tuned here.", "",
             "| clip | run | frames with a pose | " + " | ".join(joints) + " | joints within 1.5x (median, p95) |",
             "|---|---|---:|" + "---:|" * len(joints) + "---|"]
    for r in rows:
        off = r["offline"]
        lines.append(f"| {r['clip']} | offline (graphs/video.yaml) | {off['posed']:.0%} | " + " | ".join(
            f"{_f(off['limits'][j]['median_offset'])} / {_f(off['limits'][j]['p95_offset'])}" for j in joints) + " | |")
        for lv in r["live"]:
            looped = lv.get("passes", 1) > 1
            run = _label(lv) + (f", looped {lv['passes']}x" if looped else "")
            if lv["scores"] is None:
                lines.append(f"| {r['clip']} | {run} | exit {lv['exit']}: {lv['error'].strip()} |" + " |" * (len(joints) + 1))
                continue
            rat = ratios(lv["scores"], off["limits"])
            same = ratios(lv["scores"], off["same_frames"][lv.get("key", str(lv["speed"]))])
            n_med = sum(1 for a, _ in rat.values() if a is not None and a <= TARGET_RATIO)
            n_p95 = sum(1 for _, b in rat.values() if b is not None and b <= TARGET_RATIO)
            s_med = sum(1 for a, _ in same.values() if a is not None and a <= TARGET_RATIO)
            s_p95 = sum(1 for _, b in same.values() if b is not None and b <= TARGET_RATIO)
            worst = max((a for a, _ in rat.values() if a is not None), default=None)
            worst95 = max((b for _, b in rat.values() if b is not None), default=None)
            posed = f"{lv['posed']:.0%}" + (f" (last pass {lv['posed_last_pass']:.0%})" if looped else "")
            lines.append(
                f"| {r['clip']} | {run} | {posed} | " + " | ".join(
                    f"{_f(lv['scores'][j]['median_offset'])} / {_f(lv['scores'][j]['p95_offset'])}" for j in joints)
                + f" | {n_med}, {n_p95} of {len(joints)} (worst {_f(worst, 2)}x, {_f(worst95, 2)}x); on the live "
                  f"run's frames {s_med}, {s_p95} |")
            if lv.get("scores_off_seam"):
                rs = ratios(lv["scores_off_seam"], off["limits"])
                lines.append(
                    f"| {r['clip']} | {run}, each pass's first {SEAM_FRAMES} frames left out | | " + " | ".join(
                        f"{_f(lv['scores_off_seam'][j]['median_offset'])} / {_f(lv['scores_off_seam'][j]['p95_offset'])}"
                        for j in joints)
                    + f" | {sum(1 for a, _ in rs.values() if a is not None and a <= TARGET_RATIO)}, "
                      f"{sum(1 for _, b in rs.values() if b is not None and b <= TARGET_RATIO)} of {len(joints)} |")
    lines += ["", "Cells: median / p95 mm after the per-joint offset. The ratios are live / offline over the offline "
              "run's frames; \"on the live run's frames\": the offline run scored on the frames the live run gave "
              "only."]
    stages = [n for n, _ in truth.FULL_STAGES]
    if all("budget" in lv for r in rows for lv in r["live"] if lv["scores"] is not None) and \
            all("budget" in r["offline"] for r in rows):
        lines += ["", "Stage by stage (the same scoring of each stage's output, bench.truth.FULL_STAGES; the later "
                  "stages turned back by each run's own heading and scale): the mean of the 13 joints' medians / the "
                  "largest p95, mm after the per-joint offset; and each run's scale and heading.", "",
                  "| clip | run | " + " | ".join(stages) + " | scale | heading |", "|---|---|" + "---:|" * (len(stages) + 2)]
        for r in rows:
            runs = [("offline", r["offline"])] + [(_label(lv), lv) for lv in r["live"] if lv["scores"]]
            for label, x in runs:
                lines.append(f"| {r['clip']} | {label} | " + " | ".join(_pooled(x["budget"].get(n)) for n in stages)
                             + f" | {_f(x.get('scale'), 3)} | {_f(x.get('heading_deg'), 1)} |")
        lines.append("")
        for r in rows:
            for lv in r["live"]:
                if not lv["scores"]:
                    continue
                gap = [(n, _mean_median(lv["budget"].get(n)) - _mean_median(r["offline"]["budget"].get(n))) for n in stages]
                rise = [(stages[i], gap[i][1] - gap[i - 1][1]) for i in range(1, len(gap))]
                n, d = max(rise, key=lambda x: x[1])
                lines.append(f"- {r['clip']} {_label(lv)}: the mean median {gap[0][1]:+.0f} mm against offline at "
                             f"triangulate, {gap[-1][1]:+.0f} mm at limits; the largest rise at {n} ({d:+.0f} mm)")
        if all("by_lag" in x for r in rows for x in [r["offline"]] + [lv for lv in r["live"] if lv["scores"]]):
            lines += ["", "Against the truth k frames earlier (limits/body, the mean of the 13 joints' medians after "
                      "the per-joint offset, mm; each pass's first k frames left out): the least where the output "
                      "trails the truth by k frames.", "",
                      "| clip | run | " + " | ".join(f"k={k} ({k * 1000 / truth.FPS:.0f} ms)" for k in LAGS) + " |",
                      "|---|---|" + "---:|" * len(LAGS)]
            for r in rows:
                for label, x in [("offline", r["offline"])] + [(_label(lv), lv) for lv in r["live"]
                                                               if lv["scores"]]:
                    lines.append(f"| {r['clip']} | {label} | " + " | ".join(_f(x["by_lag"][str(k)]) for k in LAGS) + " |")
        lines += ["", "A causal live filter's output trails the truth by its lag (the One Euro filter, the live "
                  "spline stage until issue #28's mend: 36 ms on the walk and 61 ms on the dance in \"Live filter (One "
                  "Euro)\", whose error was taken against the truth shifted by that lag; the spline one frame late since: "
                  "none at its stamp); the offline spline is a whole-take fit with no lag. A trailing hand or foot is off by its speed times the lag, which the per-joint offset does not take out (the "
                  "limbs swing back and forth). Where the least error is at k > 0, that part of the gap to offline is "
                  "the lag; the rest is the other live stages (the stage table):"]
        for r in rows:
            for lv in r["live"]:
                if lv["scores"] and "by_lag" in lv:
                    best = min(lv["by_lag"], key=lv["by_lag"].get)
                    lines.append(f"- {r['clip']} {_label(lv)}: {_f(lv['by_lag']['0'])} mm at the same instant, "
                                 f"{_f(lv['by_lag'][best])} mm against the truth {best} frame(s) earlier (offline: "
                                 f"{_f(r['offline']['by_lag']['0'])} mm at the same instant)")
    return "\n".join(lines) + "\n"


def _mean_median(scores: dict | None) -> float:
    med = [v["median_offset"] for v in (scores or {}).values() if v["median_offset"] is not None]
    return float(np.mean(med)) if med else float("nan")


def _pooled(scores: dict | None) -> str:
    if not scores:
        return "-"
    med = [v["median_offset"] for v in scores.values() if v["median_offset"] is not None]
    p95 = [v["p95_offset"] for v in scores.values() if v["p95_offset"] is not None]
    return f"{np.mean(med):.0f} / {max(p95):.0f}" if med else "-"


def targets_summary(soak_r: dict, truth_r: dict, looped_r: dict) -> list[str]:
    """The issue's targets, one line each, from the three parts' figures."""
    lines = []
    walk = next((r for r in looped_r["rows"] if r["take"] == "render walk"), None)
    v = (walk or {}).get("vmc") or {}
    lo, hi = designed_lag_s()
    det = looped_r["detector"][0]
    lines.append(f"- >= 25 poses/s, p50 <= 80 ms, p95 <= 120 ms (the walk's two 640x480 videos looped, at vmc): "
                 f"{_num(v.get('rate_hz'), 1)} poses/s, p50 {_num(v.get('latency_ms_p50'))} ms, p95 "
                 f"{_num(v.get('latency_ms_p95'))} ms: not met. The stages hold a frame {lo * 1000:.0f}-{hi * 1000:.0f} ms "
                 "by design (bench.live.designed_lag_s: outlier_filter's settle and stride, limit_filter's lag_s), more "
                 f"than the p50 target before any queueing; MediaPipe takes {det['cpu_ms']:.0f} ms of CPU a 640x480 frame "
                 f"({det['wall_ms']:.0f} ms of wall time in this run's load), two cameras at 30 fps "
                 f"{2 * 30 * det['cpu_ms'] / 1000:.2f} of a core: the rest of the latency is the shared machine's queueing.")
    for r in truth_r["rows"]:
        for lv in r["live"]:
            if lv["scores"] is None:
                lines.append(f"- live within {TARGET_RATIO:g}x of offline, {r['clip']} at {lv['speed']:g}x: the run "
                             f"failed (exit {lv['exit']})")
                continue
            rat = ratios(lv["scores"], r["offline"]["limits"])
            med = sum(1 for a, _ in rat.values() if a is not None and a <= TARGET_RATIO)
            p95 = sum(1 for _, b in rat.values() if b is not None and b <= TARGET_RATIO)
            lines.append(f"- live within {TARGET_RATIO:g}x of offline against the truth, {r['clip']} "
                         f"{'(held out) ' if r['clip'] != 'walk' else ''}at {lv['speed']:g}x: {med} of {len(rat)} joints' "
                         f"medians, {p95} of {len(rat)} p95s, over the {lv['posed']:.0%} of frames with a pose")
    sv = soak_verdict(soak_r["soak"])
    if "rate" in sv:
        lines.append(f"- soak ({soak_r['soak']['seconds'] / 60:g} min): rate and latency within 10 % of the first "
                     f"minute's: not met ({sv['rate'][1]:.0%}, {sv['p50'][1]:.0%}, {sv['p95'][1]:.0%}; the load rose "
                     f"from {soak_r['meta']['load'].split(',')[0]} to {soak_r['meta'].get('load_end', '-').split(',')[0]}); "
                     f"memory growth {sv['growth_total_mb']:+.0f} MB: {'met' if sv['growth_total_mb'] <= 50 else 'not met'}; "
                     f"no node restarted: {'met' if not sv['restarts'] else 'not met'}")
    big = [r for r in looped_r["rows"] if r["take"] == "Pose2Sim demo"]
    lines.append("- 1080x1920: " + "; ".join(
        f"{r['size']}: {_num((r['vmc'] or {}).get('rate_hz'), 1)} poses/s, p50 {_num((r['vmc'] or {}).get('latency_ms_p50'))} ms, "
        f"p95 {_num((r['vmc'] or {}).get('latency_ms_p95'))} ms, {r['sent']} poses of {r['frames']} frames" for r in big)
        + " (the tables below)")
    return lines


def format_report(soak_r: dict, truth_r: dict, looped_r: dict) -> str:
    return "\n".join([f"## {REPORT_SECTION}", "",
                      "Issue #28's targets measured (the live pose against the truth, the 10-minute soak, the "
                      "1080x1920 figures, where the latency goes); each part's command, date and load beside it. "
                      "Five agents share the 2 cores (the load averages beside each part): the times are these "
                      "runs', not the machine's best.", "", *targets_summary(soak_r, truth_r, looped_r), "",
                      format_tables(truth_r["rows"], truth_r["meta"]), format_looped(looped_r),
                      format_soak(soak_r["soak"], soak_r["meta"])])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", help="keep the figures in this JSON file")
    ap.add_argument("--from-json", help="format this file's figures, run nothing")
    ap.add_argument("--clips", default="walk,dance")
    ap.add_argument("--runs", default=",".join(f"{s:g}:{n}" for s, n in RUNS), help="speed:passes,...")
    ap.add_argument("--graphs", default="live_pose", help="graphs/NAME.yaml, comma-separated, run in turn")
    ap.add_argument("--section", nargs=3, metavar=("SOAK", "TRUTH", "LOOPED"),
                    help="format the saved figures (bench/live.py --soak's, this bench's --json, bench/live.py "
                         f"--looped's) as the section {REPORT_SECTION!r}; with --write into bench/RESULTS.md")
    ap.add_argument("--write", action="store_true", help="with --section: write it into bench/RESULTS.md")
    a = ap.parse_args(argv)
    if a.section:
        soak_r, truth_r, looped_r = (json.loads(Path(f).read_text()) for f in a.section)
        soak_r["soak"]["bins"] = soak_bins(soak_r["soak"])
        results.print_and_write(REPORT_SECTION, format_report(soak_r, truth_r, looped_r), a.write)
        return 0
    if a.from_json:
        saved = json.loads(Path(a.from_json).read_text())
    else:
        meta = {"date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
                "machine": results.machine("mediapipe 0.10.21"), "command": "python bench/live_truth.py",
                "load": ", ".join(f"{x:.1f}" for x in os.getloadavg())}
        with tempfile.TemporaryDirectory() as tmp:
            runs = tuple((float(x.split(":")[0]), int(x.split(":")[1])) for x in a.runs.split(","))
            saved = {"rows": bench(RENDER, Path(tmp), tuple(a.clips.split(",")), runs, tuple(a.graphs.split(","))),
                     "meta": meta}
        if a.json:
            Path(a.json).write_text(json.dumps(saved, indent=1, default=str))
    print(format_tables(saved["rows"], saved["meta"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
