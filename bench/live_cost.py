"""The live graph's Python stages' CPU per frame, this checkout against a reference one (issue #28).

    python bench/live_cost.py [--reference ../main] [--repeats 5] [--clips walk:cam1+cam2,dance:cam2+cam3]

The renders' precomputed MediaPipe landmarks (../shared/data/render/CLIP/mediapipe) of two cameras are
played frame by frame as the live triangulate and ik stages do, and timed (time.perf_counter, the
median over `repeats`, the two checkouts back to back in each repeat, so a ratio is measured in one run):

- per function, in this process (the reference's modules loaded from its files beside ours):
  refine_with_bone_lengths on each live frame (T = 1, dense) and on the take at once (T = 120, sparse:
  take_holding_bone_lengths' call), LeftRightWindow.push (window 30, LIMB_LEFT_RIGHT), solve_full_body
  on one frame (the previous frame's pose carried); inputs captured once from this checkout's live run;
- per stage, each checkout in its own process (PYTHONPATH = that checkout, CPU time of the loop):
  LivePoseTriangulation.push over the take (left/right window, bone hold), then solve_full_body frame
  by frame on its held points.

Prints a table and the largest differences between the two checkouts' outputs.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path and __name__ == "__main__" and "--worker" not in sys.argv:
    sys.path.insert(0, str(ROOT))


def _load(root: Path, module: str, alias: str):
    sys.dont_write_bytecode = True          # the reference checkout is read, never written to
    spec = importlib.util.spec_from_file_location(alias, root / (module.replace(".", "/") + ".py"))
    mod = importlib.util.module_from_spec(spec)
    sys.modules[alias] = mod
    spec.loader.exec_module(mod)
    return mod


def _frames(clip: str, cams: list[str]):
    from bench.renders import RENDER, render_keypoints
    from motion.capture import pose
    from motion.capture.multiview import load_camera_group

    group = load_camera_group(RENDER / clip / "calib.yaml", cams)
    kp = [render_keypoints(clip, c) for c in cams]
    frames = []
    for f in range(len(kp[0][0])):
        rs = [pose.effectors_from_keypoints(kp[v][0][f], kp[v][1][f], group.cameras[v].width,
                                            group.cameras[v].height, 0.5) for v in range(len(cams))]
        frames.append(tuple(np.stack([getattr(r, a) for r in rs]) for a in
                            ("effectors_px", "effectors_conf", "effectors_reason", "keypoints_px", "keypoints_conf")))
    return group, frames


def _ik_input(group, triangulations, held):
    """The solver's KEYPOINTS (T, 16, 3) of the live run: its held effectors and limbs, the nose and ears."""
    from motion.body.full import KEYPOINTS, estimate_full_body
    from motion.capture.pose import BODY_POINT_KEYPOINTS, body_points_of

    body_pts, body_ok, _ = body_points_of(group, triangulations, held=held)
    names = ("Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot") + tuple(BODY_POINT_KEYPOINTS)
    eff = np.stack([r.positions for r in triangulations])
    allp = np.concatenate([eff, body_pts], axis=1)
    pts = np.stack([allp[:, names.index(n)] for n in KEYPOINTS], axis=1)
    valid = np.isfinite(pts).all(-1)
    return pts, valid, estimate_full_body(pts, valid)


def worker(clip: str, cams: list[str]) -> dict:
    """One checkout's live stages over the take (CPU s of each loop) and what they output."""
    from motion.body.full import solve_full_body
    from motion.capture import pose

    import scipy.optimize  # noqa: F401  (imported by the first bone hold: not a frame's cost)

    group, frames = _frames(clip, cams)
    live = pose.LivePoseTriangulation(group)
    t0 = time.process_time()
    out, held = [], []
    for fr in frames:
        out.append(live.push(*fr))
        held.append(live.held_limbs)
    t_tri = time.process_time() - t0
    pts, valid, body = _ik_input(group, out, np.array(held))
    t0 = time.process_time()
    prev, rot = None, []
    for f in range(len(pts)):
        prev = solve_full_body(pts[f:f + 1], valid[f:f + 1], body, previous=prev)
        rot.append(prev.rotations[0])
    t_ik = time.process_time() - t0
    return {"triangulate_ms": 1e3 * t_tri / len(frames), "ik_ms": 1e3 * t_ik / len(frames),
            "positions": np.array([r.positions for r in out]).tolist(), "rotations": np.array(rot).tolist()}


def _median_ms(fn, calls, repeats):
    return statistics.median(_time(fn, calls) for _ in range(repeats))


def _time(fn, calls):
    t0 = time.perf_counter()
    for a, k in calls:
        fn(*a, **k)
    return 1e3 * (time.perf_counter() - t0) / len(calls)


def per_function(reference: Path, clip: str, cams: list[str], repeats: int) -> list[dict]:
    import motion.capture.multiview as mv
    from motion.body import full
    from motion.capture import pose

    old_mv = _load(reference, "motion.capture.multiview", "reference_multiview")
    old_full = _load(reference, "motion.body.full", "reference_full")
    group, frames = _frames(clip, cams)
    refine_calls, pushes = [], []
    real_refine, real_push = mv.refine_with_bone_lengths, mv.LeftRightWindow.push

    def spy_refine(*a, **k):
        refine_calls.append((a, k))
        return real_refine(*a, **k)

    def spy_push(self, *a):
        pushes.append((a, {}))
        return real_push(self, *a)

    mv.refine_with_bone_lengths, mv.LeftRightWindow.push = spy_refine, spy_push
    try:
        live = pose.LivePoseTriangulation(group)
        out, held = [], []
        for fr in frames:
            out.append(live.push(*fr))
            held.append(live.held_limbs)
        live_refine = list(refine_calls)
        refine_calls.clear()
        pose.take_holding_bone_lengths(group, out)
        clip_refine = list(refine_calls)
    finally:
        mv.refine_with_bone_lengths, mv.LeftRightWindow.push = real_refine, real_push
    pts, valid, body = _ik_input(group, out, np.array(held))
    old_body = old_full.FullBody(**{k: getattr(body, k) for k in body.length_fields()}, measured=body.measured)
    kw = dict(track_max_px=15.0, **pose.LIMB_LEFT_RIGHT)
    rows = []

    def both(name, old_fn, new_fn, calls, per, diff):
        t_old, t_new = [], []
        for _ in range(repeats):
            t_old.append(_time(old_fn, calls))
            t_new.append(_time(new_fn, calls))
        old_ms, new_ms = statistics.median(t_old), statistics.median(t_new)
        rows.append({"clip": f"{clip} {'+'.join(cams)}", "function": name, "per": per, "calls": len(calls),
                     "old_ms": old_ms, "new_ms": new_ms, "ratio": old_ms / new_ms, "max_diff": diff})

    def refine_diff(calls):
        return max(float(np.nanmax(np.abs(old_mv.refine_with_bone_lengths(*a, **k) - mv.refine_with_bone_lengths(*a, **k)),
                                   initial=0.0)) for a, k in calls)

    both("refine_with_bone_lengths (live, T=1)", old_mv.refine_with_bone_lengths, mv.refine_with_bone_lengths,
         live_refine, "frame", f"{1e3 * refine_diff(live_refine):.1e} mm")
    T = clip_refine[0][0][1].shape[1]
    both(f"refine_with_bone_lengths (take, T={T})", old_mv.refine_with_bone_lengths, mv.refine_with_bone_lengths,
         clip_refine, "take", f"{1e3 * refine_diff(clip_refine):.1e} mm")

    def window_run(mod):
        w = mod.LeftRightWindow(group, 30, **kw)
        return [w.push(*a) for a, _ in pushes]

    # A fresh window each run: a push's cost depends on how full the window is.
    t_old, t_new = [], []
    for _ in range(repeats):
        for mod, ts in ((old_mv, t_old), (mv, t_new)):
            t0 = time.perf_counter()
            o = window_run(mod)
            ts.append(1e3 * (time.perf_counter() - t0) / len(pushes))
            if mod is old_mv:
                o_old = o
    same = all((a.swapped == b.swapped).all() for a, b in zip(o_old, o))
    pdiff = max(float(np.nanmax(np.abs(a.points - b.points), initial=0.0)) for a, b in zip(o_old, o))
    rows.append({"clip": f"{clip} {'+'.join(cams)}", "function": "LeftRightWindow.push (window 30)", "per": "frame",
                 "calls": len(pushes), "old_ms": statistics.median(t_old), "new_ms": statistics.median(t_new),
                 "ratio": statistics.median(t_old) / statistics.median(t_new),
                 "max_diff": f"swaps {'same' if same else 'DIFFER'}, points {1e3 * pdiff:.1e} mm"})

    def ik_run(mod, b):
        prev, out_rot = None, []
        for f in range(len(pts)):
            prev = mod.solve_full_body(pts[f:f + 1], valid[f:f + 1], b, previous=prev)
            out_rot.append(prev.rotations[0])
        return np.array(out_rot)

    t_old, t_new = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r_old = ik_run(old_full, old_body)
        t1 = time.perf_counter()
        r_new = ik_run(full, body)
        t2 = time.perf_counter()
        t_old.append(1e3 * (t1 - t0) / len(pts))
        t_new.append(1e3 * (t2 - t1) / len(pts))
    rows.append({"clip": f"{clip} {'+'.join(cams)}", "function": "solve_full_body (one frame, previous carried)",
                 "per": "frame", "calls": len(pts), "old_ms": statistics.median(t_old),
                 "new_ms": statistics.median(t_new), "ratio": statistics.median(t_old) / statistics.median(t_new),
                 "max_diff": f"{float(np.nanmax(np.abs(r_old - r_new), initial=0.0)):.1e} deg"})
    return rows


def per_stage(reference: Path, clip: str, cams: list[str], repeats: int) -> dict:
    runs = {"reference": [], "this": []}
    outputs = {}
    for _ in range(repeats):
        for name, root in (("reference", reference), ("this", ROOT)):
            env = dict(os.environ, PYTHONPATH=str(root), PYTHONDONTWRITEBYTECODE="1")
            res = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", clip, "+".join(cams)],
                                 env=env, cwd=str(ROOT), capture_output=True, text=True, check=True)
            r = json.loads(res.stdout.splitlines()[-1])
            runs[name].append((r["triangulate_ms"], r["ik_ms"]))
            outputs[name] = r
    med = {k: [statistics.median(x[i] for x in v) for i in range(2)] for k, v in runs.items()}
    pos = np.abs(np.array(outputs["reference"]["positions"], float) - np.array(outputs["this"]["positions"], float))
    rot = np.abs(np.array(outputs["reference"]["rotations"], float) - np.array(outputs["this"]["rotations"], float))
    return {"clip": f"{clip} {'+'.join(cams)}", "triangulate_ms": med, "ik_ms": None, "runs": runs,
            "positions_max_diff_mm": 1e3 * float(np.nanmax(pos, initial=0.0)),
            "rotations_max_diff_deg": float(np.nanmax(rot, initial=0.0))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reference", type=Path, default=ROOT.parent / "main", help="the checkout compared with (default ../main)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--clips", default="walk:cam1+cam2,dance:cam2+cam3")
    ap.add_argument("--worker", nargs=2, metavar=("CLIP", "CAMS"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(worker(a.worker[0], a.worker[1].split("+"))))
        return 0
    if not (a.reference / "motion" / "capture" / "multiview.py").is_file():
        ap.error(f"--reference {a.reference}: not a checkout of this project (no motion/capture/multiview.py)")
    print(f"{time.strftime('%Y-%m-%d %H:%M', time.gmtime())} UTC, reference {a.reference.resolve()}, "
          f"this {ROOT}, {os.cpu_count()} cores, repeats {a.repeats} (medians)")
    print("| clip | function | per | old ms | new ms | old/new | old vs new |")
    print("|---|---|---|---:|---:|---:|---|")
    for spec in a.clips.split(","):
        clip, cams = spec.split(":")
        for r in per_function(a.reference, clip, cams.split("+"), a.repeats):
            print(f"| {r['clip']} | {r['function']} | {r['per']} | {r['old_ms']:.2f} | {r['new_ms']:.2f} | "
                  f"{r['ratio']:.2f} | {r['max_diff']} |", flush=True)
    print("\n| clip | stage (own process, CPU per frame) | reference ms | this ms | ratio |")
    print("|---|---|---:|---:|---:|")
    for spec in a.clips.split(","):
        clip, cams = spec.split(":")
        s = per_stage(a.reference, clip, cams.split("+"), a.repeats)
        for i, name in enumerate(("triangulate (LivePoseTriangulation.push)", "ik (solve_full_body, one frame)")):
            ref, new = s["triangulate_ms"]["reference"][i], s["triangulate_ms"]["this"][i]
            print(f"| {s['clip']} | {name} | {ref:.2f} | {new:.2f} | {ref / new:.2f} |", flush=True)
        print(f"  outputs: positions max diff {s['positions_max_diff_mm']:.1e} mm, "
              f"rotations {s['rotations_max_diff_deg']:.1e} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
