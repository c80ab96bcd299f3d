"""Benchmark of the full-body skeleton on the shared BVH clips: every joint against the truth.

For each clip in ../shared/data/mocap/:
- truth: the clip's 13 keypoints (five end-effectors, shoulders, elbows, hips, knees) in the shared
  frame, as motion.formats.bvh.clip_effector_tracks gives them (no ears or nose in these rigs: the
  head's own orientation is not scored), and the joint rotations of the truth solved on the body
  the pipeline used (motion.body.full.solve_full_body on the clean keypoints), issue #10's rule;
- input: the bench's noise model (motion.curves.noise.corrupt_tracks: 5 mm across and 15 mm along
  the depth of a camera in front, 2 % dropouts, 4 % gross outliers of 15-40 cm in bursts of 1-4
  frames) applied to every keypoint (the 13 in groups of five, one seed each);
- the pipeline, as the offline graph's stages would run it, library calls in one process:
  motion.curves.outliers.detect_outliers, motion.curves.splines.fit_positions (GCV or a cut-off),
  motion.body.full.estimate_full_body (the body measured from the noisy take itself),
  solve_full_body, limit_and_refit_full;
- metrics: each joint's position RMSE (mm) against the truth (the 13 keypoint joints and the
  Hips and Neck, at the hips' and shoulders' midpoints) over the frames the pipeline marks valid
  (seen or bridged), and over every frame (held ones included) as a second figure; each joint's
  rotation error (median degrees, the angle of the relative rotation) against the truth on the
  same body; each bone length against the one measured on the clean
  clip (per cent).

Settings (the smoothing of the positions, solve_full_body's limb mode, the angles' smoothing) are chosen on TUNED (07_03, 16_15); 16_36, 13_32 and the Xia clip are
held out and reported apart.

    python bench/whole_body_clips.py            # prints the tables
    python bench/whole_body_clips.py --write    # ... and writes the section of bench/RESULTS.md
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from motion.body.full import (HUMANOID_JOINTS, Flag, LIMB_KEYPOINTS, FullBody, estimate_full_body,  # noqa: E402
                              full_body_fk, keypoints_from_limbs, limit_and_refit_full, rotation_difference_deg,
                              solve_full_body, LIMB_MODES)
from motion.curves.noise import corrupt_tracks  # noqa: E402
from motion.curves.outliers import detect_outliers  # noqa: E402
from motion.curves.splines import fit_positions  # noqa: E402
from motion.formats.bvh import clip_effector_tracks, parse_bvh  # noqa: E402

MOCAP = ROOT.parent / "shared" / "data" / "mocap"
SECTION = "Whole body on the BVH clips"
TUNED = ("07_03", "16_15")
HELD_OUT = ("16_36", "13_32", "xia_neutral_walk_01")
RMSE_TARGET_MM = 15.0
ROTATION_TARGET_DEG = 5.0
# The joints placed at keypoints (scored by position) and where each sits.
SCORED = {"Hips": ("LeftHip", "RightHip"), "Neck": ("LeftShoulder", "RightShoulder"), "Head": ("Head",),
          "LeftArm": ("LeftShoulder",), "RightArm": ("RightShoulder",), "LeftForeArm": ("LeftElbow",),
          "RightForeArm": ("RightElbow",), "LeftHand": ("LeftHand",), "RightHand": ("RightHand",),
          "LeftUpLeg": ("LeftHip",), "RightUpLeg": ("RightHip",), "LeftLeg": ("LeftKnee",),
          "RightLeg": ("RightKnee",), "LeftFoot": ("LeftFoot",), "RightFoot": ("RightFoot",)}
# Rotations scored: every joint the keypoints drive (not the head's own turn: no ears in these rigs;
# not the hands: they have no orientation of their own; not the feet: they follow the pelvis).
ROTATED = ("Hips", "Spine", "Chest", "Neck", "LeftShoulder", "RightShoulder", "LeftArm", "RightArm",
           "LeftForeArm", "RightForeArm", "LeftUpLeg", "RightUpLeg", "LeftLeg", "RightLeg")
# Settings tried on the tuning clips: the positions' smoothing x solve_full_body's limb mode x the
# angles' smoothing in limit_and_refit_full (none: kept frames unchanged). solve_full_body's swivel
# bend (0 or 6°) made no difference on them (every figure the same to 0.1 mm): its default stays.
POSITION_SMOOTHINGS = {"gcv": {"smoothing": "gcv"}, "6 Hz": {"cutoff_hz": 6.0}}
ANGLE_SMOOTHINGS = {"none": {}, "gcv": {"smoothing": "gcv"}, "10 Hz": {"cutoff_hz": 10.0}}
SMOOTHINGS = {f"positions {p}, {limbs}, angles {a}": (POSITION_SMOOTHINGS[p], limbs, ANGLE_SMOOTHINGS[a])
              for p in POSITION_SMOOTHINGS for limbs in LIMB_MODES for a in ANGLE_SMOOTHINGS}
DEFAULT_SMOOTHING = "positions gcv, fit, angles none"


def clip_keypoints(path: Path):
    tracks = clip_effector_tracks(parse_bvh(path.read_text(), str(path)), str(path))
    return tracks.times, keypoints_from_limbs(tracks.positions, tracks.bases, tracks.middles)


def corrupt_keypoints(times, clean, seed: int):
    """The noise model on every keypoint: corrupt_tracks takes five points, so groups of five, a
    seed each (the last group padded with copies, which are dropped)."""
    k = clean.shape[1]
    noisy = np.empty_like(clean)
    valid = np.empty(clean.shape[:2], bool)
    for g, start in enumerate(range(0, k, 5)):
        idx = np.arange(start, start + 5) % k
        nz, v, _ = corrupt_tracks(times, clean[:, idx], seed + g)
        take = slice(0, min(5, k - start))
        noisy[:, start:start + 5][:, take] = nz[:, take]
        valid[:, start:start + 5][:, take] = v[:, take]
    return noisy, valid


def pipeline(times, noisy, valid, setting):
    """The offline stages in one process: (body, pose after the limits, seconds)."""
    smoothing, limbs, angles = setting
    t0 = time.perf_counter()
    valid = valid & ~detect_outliers(times, noisy, valid)
    points = np.where(valid[..., None], noisy, np.nan)
    fitted, ok = fit_positions(times, points, valid, times, **smoothing)
    body = estimate_full_body(fitted, ok, names=LIMB_KEYPOINTS)
    pose = solve_full_body(fitted, ok, body, names=LIMB_KEYPOINTS, limbs=limbs)
    rotations, rvalid, flags = limit_and_refit_full(times, pose.rotations, pose.valid, **angles)
    return body, pose._replace(rotations=rotations, valid=rvalid, flags=flags), time.perf_counter() - t0


# The joint whose validity says whether a scored joint's position was solved (its chain's last link).
VALID_FROM = {"Neck": "Chest", "Head": "Neck", "LeftArm": "LeftShoulder", "RightArm": "RightShoulder"}


def score(times, clean, body: FullBody, pose, limbs: str) -> dict:
    """Position RMSE (mm) per joint over the frames the pipeline marks valid (as the seed's bench
    scores effectors.csv's finite rows) and over every frame; coverage; rotation medians."""
    truth_pose = solve_full_body(clean, np.ones(clean.shape[:2], bool), body, names=LIMB_KEYPOINTS,
                                 limbs=limbs)
    got = full_body_fk(pose.root_position, pose.rotations, body)
    rmse, rmse_all, covered = {}, {}, {}
    for joint, kps in SCORED.items():
        want = np.mean([clean[:, LIMB_KEYPOINTS.index(k)] for k in kps], axis=0)
        d = np.linalg.norm(got[:, HUMANOID_JOINTS.index(joint)] - want, axis=1)
        ok = pose.valid[:, HUMANOID_JOINTS.index(VALID_FROM.get(joint, joint))]
        rmse[joint] = float(np.sqrt(np.mean(d[ok] ** 2)) * 1000.0)
        rmse_all[joint] = float(np.sqrt(np.mean(d ** 2)) * 1000.0)
        covered[joint] = float(ok.mean())
    diff = rotation_difference_deg(pose.rotations, truth_pose.rotations)
    rot = {j: float(np.median(diff[:, HUMANOID_JOINTS.index(j)])) for j in ROTATED}
    return {"rmse_mm": rmse, "rmse_all_mm": rmse_all, "covered": covered, "rot_deg": rot}


def body_error(body: FullBody, reference: FullBody) -> dict:
    return {f: getattr(body, f) / getattr(reference, f) - 1.0 for f in reference.measured}


def bench_clip(path: Path, seed: int, smoothings) -> dict:
    times, clean = clip_keypoints(path)
    noisy, valid = corrupt_keypoints(times, clean, seed)
    reference = estimate_full_body(clean, np.ones(clean.shape[:2], bool), names=LIMB_KEYPOINTS)
    out = {"frames": len(times), "fps": 1.0 / float(np.median(np.diff(times))), "runs": {}}
    for name in smoothings:
        body, pose, secs = pipeline(times, noisy, valid, SMOOTHINGS[name])
        s = score(times, clean, body, pose, SMOOTHINGS[name][1])
        s.update(seconds=secs, body=body_error(body, reference),
                 rejected=int((pose.flags == Flag.JOINT_LIMIT).sum()),
                 held=int((~np.delete(pose.valid, HUMANOID_JOINTS.index("Head"), axis=1)).sum()))
        out["runs"][name] = s
    return out


def _worst(d: dict) -> tuple[str, float]:
    k = max(d, key=d.get)
    return k, d[k]


def format_section(res: dict, chosen: str, meta: dict) -> str:
    lines = [f"## {SECTION}", "",
             f"`python bench/whole_body_clips.py --write` ({meta['date']}, {meta['machine']}; load "
             f"average {meta['load']}; {meta['wall']:.0f} s). The full-body skeleton (motion.body.full) on the shared "
             "BVH clips' 13 keypoints with the bench's noise model on every one (5/15 mm, 2 % dropouts, 4 % "
             "outliers of 15-40 cm), through outliers -> splines -> body estimate -> solve -> limits and "
             "refit, in one process. Position RMSE of each joint against the clip's own joints; "
             "rotation error: median angle of each joint's rotation against the truth solved on the same "
             "body (the head's own turn is not scored: these rigs have no ears or nose). Settings (the positions' "
             "smoothing, solve_full_body's limb mode, the angles' smoothing in limit_and_refit_full) chosen on "
             f"{', '.join(TUNED)} (**{chosen}**: the smallest sum over them of worst joint RMSE / 15 mm + worst "
             f"joint rotation / 5°, ties to the library's defaults); {', '.join(HELD_OUT)} held out. Positions are "
             "scored on the frames "
             "the pipeline marks valid (seen, or bridged by the refit), as the seed's bench scores effectors.csv's "
             "finite rows; the row below the table gives every frame, the held ones (a keypoint missing at a "
             "clip's end, beyond any bridge) included.", ""]
    lines += ["Settings on the tuning clips (worst joint RMSE mm / worst joint median rotation deg):", "",
              "| setting | " + " | ".join(TUNED) + " |", "|---|" + "---|" * len(TUNED)]
    for name in SMOOTHINGS:
        cells = []
        for c in TUNED:
            r = res.get(c, {"runs": {}})["runs"].get(name)
            cells.append("-" if r is None else f"{_worst(r['rmse_mm'])[1]:.1f} / {_worst(r['rot_deg'])[1]:.1f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", f"With {chosen}, each joint's position RMSE (mm) over its valid frames:", ""]
    clips = [c for c in (*TUNED, *HELD_OUT) if c in res]
    head = "| | " + " | ".join(f"{c}{' (held out)' if c in HELD_OUT else ''}" for c in clips) + " |"
    lines += [head.replace("| |", "| joint |", 1), "|---|" + "---|" * len(clips)]
    for joint in SCORED:
        lines.append(f"| {joint} | " + " | ".join(f"{res[c]['runs'][chosen]['rmse_mm'][joint]:.1f}" for c in clips) + " |")
    lines.append("| worst joint, every frame (held ones too) | " + " | ".join(
        "{} {:.1f}".format(*_worst(res[c]["runs"][chosen]["rmse_all_mm"])) for c in clips) + " |")
    lines.append("| frames valid (fewest of the joints) | " + " | ".join(
        f"{100 * min(res[c]['runs'][chosen]['covered'].values()):.1f} %" for c in clips) + " |")
    lines += ["", "Each joint's rotation error (median degrees):", "", head.replace("| |", "| joint |", 1),
              "|---|" + "---|" * len(clips)]
    for joint in ROTATED:
        lines.append(f"| {joint} | " + " | ".join(f"{res[c]['runs'][chosen]['rot_deg'][joint]:.1f}" for c in clips) + " |")
    lines += ["", "The body measured from the noisy take against the clean clip's (worst bone, per cent), "
              "joint-frames rejected by the limits (a limb's two joints count twice), joint-frames left invalid "
              "(held: gaps beyond the bridge; not counting the head's own turn, never seen here), seconds for "
              "the stages on this machine:", "",
              head, "|---|" + "---|" * len(clips)]
    for label, fmt in (("worst bone", lambda r: "{} {:+.1f} %".format(*(lambda k: (k, 100 * r['body'][k]))(
                            max(r['body'], key=lambda f: abs(r['body'][f]))))),
                       ("rejected", lambda r: str(r["rejected"])), ("held", lambda r: str(r["held"])),
                       ("seconds", lambda r: f"{r['seconds']:.2f}")):
        lines.append(f"| {label} | " + " | ".join(fmt(res[c]["runs"][chosen]) for c in clips) + " |")
    lines += ["", "Targets (every joint RMSE <= 15 mm, every rotation median <= 5°):", ""]
    for split, names in (("tuning", TUNED), ("held out", HELD_OUT)):
        for c in names:
            if c not in res:
                continue
            r = res[c]["runs"][chosen]
            wj, wr = _worst(r["rmse_mm"]), _worst(r["rot_deg"])
            ok = wj[1] <= RMSE_TARGET_MM and wr[1] <= ROTATION_TARGET_DEG
            d = res[c]["runs"].get(DEFAULT_SMOOTHING)
            default = "" if d is None or chosen == DEFAULT_SMOOTHING else (
                "; with the library's defaults ({}), which the graph runs: {} {:.1f} mm, {} {:.1f}°".format(
                    DEFAULT_SMOOTHING, *_worst(d["rmse_mm"]), *_worst(d["rot_deg"])))
            lines.append(f"- {c} ({split}): {'met' if ok else 'NOT met'} (worst {wj[0]} {wj[1]:.1f} mm, "
                         f"{wr[0]} {wr[1]:.2f}°{default})")
    return "\n".join(lines) + "\n"


def setting_score(res: dict, setting: str, clips) -> float:
    """Summed over the clips: worst joint RMSE / its target + worst joint rotation / its target."""
    return sum(_worst(res[c]["runs"][setting]["rmse_mm"])[1] / RMSE_TARGET_MM
               + _worst(res[c]["runs"][setting]["rot_deg"])[1] / ROTATION_TARGET_DEG for c in clips)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md")
    ap.add_argument("--clips", nargs="*", default=None, help="clip stems (default: all five)")
    args = ap.parse_args(argv)
    if not MOCAP.is_dir():
        print(f"no mocap clips at {MOCAP}", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    names = args.clips or [*TUNED, *HELD_OUT]
    res = {}
    for i, stem in enumerate(names):
        path = MOCAP / f"{stem}.bvh"
        smoothings = list(SMOOTHINGS) if stem in TUNED else [DEFAULT_SMOOTHING]
        res[stem] = bench_clip(path, 2000 + 10 * i, smoothings)
        r = res[stem]["runs"][DEFAULT_SMOOTHING]
        print(f"{stem}: worst joint {_worst(r['rmse_mm'])}, worst rotation {_worst(r['rot_deg'])}", flush=True)
    # The smoothing: the one with the smallest worst-joint RMSE summed over the tuning clips.
    tuned = [c for c in TUNED if c in res]
    chosen = DEFAULT_SMOOTHING
    if tuned:
        chosen = min(SMOOTHINGS, key=lambda s: (round(setting_score(res, s, tuned), 3), s != DEFAULT_SMOOTHING))
    if chosen != DEFAULT_SMOOTHING:
        for stem in names:
            if stem not in TUNED:
                res[stem]["runs"].update(bench_clip(MOCAP / f"{stem}.bvh", 2000 + 10 * names.index(stem),
                                                    [chosen])["runs"])
    meta = {"date": subprocess.run(["date"], capture_output=True, text=True).stdout.strip(),
            "machine": results.machine(), "wall": time.monotonic() - t0,
            "load": subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip().split("load average:")[-1].strip()}
    text = format_section(res, chosen, meta)
    results.print_and_write(SECTION, text, args.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
