"""Benchmark: where the elbow-flexion and trunk-twist errors come from (issue #25).

Two questions, each against the renders' truth (../shared/data/render, bench/truth.py's angle definitions,
`joint_angles`, one function for every set of points):

1. **The landmarks' floor.** Each render's precomputed MediaPipe landmarks (render/CLIP/mediapipe/camK.npy)
   triangulated by a plain DLT (no gate, no weight: bench/joint_centres.py's `dlt_points`) from all four
   cameras and from every pair: each angle's RMSE, its mean signed error per side (a bias) and the
   detector's angle regressed on the truth's (slope, intercept, the residual's spread): what no stage
   can remove without a model of the detector.
2. **A joint-centre model of the arm** like the knee's (motion/body/joint_centres.py): the true shoulder,
   elbow and wrist in the arm's own frames from the landmarks (in upper-arm lengths; ``arm_frames``),
   fitted on the walk's four cameras, applied to every set of both clips (the dance held out).
3. **Stage by stage** (`--json`, a bench/truth.py run's scores: its rows' `angles_dlt`, `angles_stages`,
   `angles`): the plain DLT of the pair, each stage's output and the BVH, so that a stage that makes an
   angle worse than the detector's answer shows (each over the frames the stage gives).

    python bench/angles.py                    # 1 and 2 (the precomputed landmarks; a few seconds)
    python bench/angles.py --json run.json    # ... and 3 of a bench/truth.py --json run
"""
from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.joint_centres import FIT_CLIP, dlt_points  # noqa: E402
from bench.renders import CAMERAS, CLIPS, RENDER  # noqa: E402
from bench.truth import FULL_STAGES, angle_rmse, joint_angles, load_truth  # noqa: E402
from bench.whole_body import POINTS  # noqa: E402

_I = {n: k for k, n in enumerate(POINTS)}
SIDES = ("Left", "Right")
ARM_POINTS = ("Shoulder", "Elbow", "Hand")
# The angles this bench is about (issue #25's worst): the rest are reported by bench/truth.py.
FOCUS = ("elbow flexion", "trunk twist")
# Fit: a landmark this far from its true joint is a swap or a miss (as motion.body.joint_centres).
FIT_MAX_ERROR_M = 0.15


# ---- 1. the landmarks' floor ---------------------------------------------------------------------
def angle_errors(points: np.ndarray, truth: np.ndarray, angle: str) -> dict:
    """One angle of `points` against the truth's (both (T, 13, 3)): RMSE, median |error|, the mean
    signed error per side (bias, degrees), and the points' angle regressed on the truth's (slope,
    intercept, residual RMS) over the frames both have."""
    a, b = joint_angles(points)[angle], joint_angles(truth)[angle]
    e = a - b
    ok = np.isfinite(e)
    if not ok.any():
        return {"rmse": None, "median_abs": None, "bias": [None] * e.shape[1], "slope": None,
                "intercept": None, "residual": None}
    x, y = b[ok], a[ok]
    A = np.c_[x, np.ones_like(x)]
    (slope, intercept), *_ = np.linalg.lstsq(A, y, rcond=None)
    bias = [float(np.mean(e[ok[:, s], s])) if ok[:, s].any() else None for s in range(e.shape[1])]
    return {"rmse": float(np.sqrt(np.mean(e[ok] ** 2))), "median_abs": float(np.median(np.abs(e[ok]))),
            "bias": bias, "slope": float(slope), "intercept": float(intercept),
            "residual": float(np.sqrt(np.mean((y - A @ (slope, intercept)) ** 2)))}


def camera_sets() -> list[tuple[str, ...]]:
    """All four cameras, then every pair."""
    return [tuple(CAMERAS), *itertools.combinations(CAMERAS, 2)]


def floor_rows(render: Path = RENDER, angles=FOCUS) -> list[dict]:
    """{clip, cameras, angle: angle_errors} of every clip's plain DLT from every camera set."""
    rows = []
    for clip in CLIPS:
        d = render / clip
        truth = load_truth(d)
        for cams in camera_sets():
            p = dlt_points(d, cams)
            rows.append({"clip": clip, "cameras": "+".join(cams),
                         **{a: angle_errors(p, truth, a) for a in angles}})
    return rows


# ---- 2. a joint-centre model of the arm -----------------------------------------------------------
def _unit(v: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / np.linalg.norm(v, axis=-1, keepdims=True)


def arm_frames(shoulder, elbow, wrist) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(upper-arm frames (T, 3, 3), forearm frames (T, 3, 3), upper-arm lengths (T,)) of one arm's
    landmarks. Upper arm: columns along it (shoulder to elbow), the bend (the forearm's direction
    square to it), their normal; forearm: along it (elbow to wrist), the bend (the upper arm's
    direction square to it), their normal. NaN where a point is missing or the arm is straight."""
    u = _unit(elbow - shoulder)
    f = wrist - elbow
    b = _unit(f - np.einsum("ti,ti->t", f, u)[:, None] * u)
    v = _unit(wrist - elbow)
    g = elbow - shoulder
    c = _unit(g - np.einsum("ti,ti->t", g, v)[:, None] * v)
    return (np.stack([u, b, np.cross(u, b)], axis=-1), np.stack([v, c, np.cross(v, c)], axis=-1),
            np.linalg.norm(elbow - shoulder, axis=-1))


def _arm(points: np.ndarray, side: str):
    s, e, w = (points[:, _I[side + n]] for n in ARM_POINTS)
    upper, fore, length = arm_frames(s, e, w)
    # the shoulder and the elbow ride on the upper arm, the wrist on the forearm
    return {"Shoulder": upper, "Elbow": upper, "Hand": fore}, length


def arm_offsets(points: np.ndarray, truth: np.ndarray) -> dict:
    """{point: (N, 3)}: the true Shoulder, Elbow, Hand in the landmarks' arm frames (upper-arm
    lengths), both sides stacked (not mirrored: the frames are the arm's own), frames with the
    landmark within FIT_MAX_ERROR_M of the joint."""
    out = {n: [] for n in ARM_POINTS}
    for side in SIDES:
        frames, length = _arm(points, side)
        for n in ARM_POINTS:
            d = truth[:, _I[side + n]] - points[:, _I[side + n]]
            local = np.einsum("tji,tj->ti", frames[n], d) / length[:, None]
            keep = np.isfinite(local).all(-1) & (np.linalg.norm(d, axis=-1) < FIT_MAX_ERROR_M)
            out[n].append(local[keep])
    return {n: np.concatenate(v) for n, v in out.items()}


def apply_arm_model(points: np.ndarray, model: dict) -> np.ndarray:
    """`points` with each arm point named in `model` ({point: (3,) offset in its arm frame, upper-arm
    lengths}) moved by it, per frame from that frame's landmarks (where the arm's frames are defined)."""
    out = points.copy()
    for side in SIDES:
        frames, length = _arm(points, side)
        for n, off in model.items():
            d = np.einsum("tij,j->ti", frames[n], np.asarray(off, float)) * length[:, None]
            ok = np.isfinite(d).all(-1)
            out[ok, _I[side + n]] += d[ok]
    return out


def fit_arm_model(render: Path = RENDER, points=ARM_POINTS) -> dict:
    """{point: mean offset (3,)} fitted on FIT_CLIP's four cameras (the dance held out)."""
    d = render / FIT_CLIP
    loc = arm_offsets(dlt_points(d, CAMERAS), load_truth(d))
    return {n: loc[n].mean(0) for n in points}


def model_rows(render: Path = RENDER) -> tuple[dict, list[dict]]:
    """(the fitted offsets' mean and spread per point, {clip, cameras, raw, elbow, all}: elbow flexion
    RMSE of the plain DLT as it is, with the elbow moved, with all three arm points moved)."""
    d = render / FIT_CLIP
    loc = arm_offsets(dlt_points(d, CAMERAS), load_truth(d))
    fit = {n: {"mean": loc[n].mean(0).tolist(), "sd": loc[n].std(0).tolist(), "frames": len(loc[n])}
           for n in ARM_POINTS}
    full = {n: np.asarray(fit[n]["mean"]) for n in ARM_POINTS}
    rows = []
    for clip in CLIPS:
        truth = load_truth(render / clip)
        for cams in camera_sets():
            p = dlt_points(render / clip, cams)
            rows.append({"clip": clip, "cameras": "+".join(cams),
                         "raw": angle_rmse(p, truth)["elbow flexion"],
                         "elbow": angle_rmse(apply_arm_model(p, {"Elbow": full["Elbow"]}), truth)["elbow flexion"],
                         "all": angle_rmse(apply_arm_model(p, full), truth)["elbow flexion"]})
    return fit, rows


# ---- 3. stage by stage ----------------------------------------------------------------------------
def stage_rows(scores: dict, angles=FOCUS) -> list[dict]:
    """{clip, pair, scored, angle: [plain DLT, each stage..., BVH]} of a bench/truth.py run's rows
    that have the angles stage by stage (`angles_stages`)."""
    rows = []
    for x in scores["rows"]:
        st = x.get("angles_stages") or {}
        if not st:
            continue
        row = {"clip": x["clip"], "pair": "+".join(x["pair"]), "scored": x.get("scored", True)}
        for a in angles:
            row[a] = [x["angles_dlt"].get(a), *(st.get(name, {}).get(a) for name, _ in FULL_STAGES),
                      x["angles"].get(a)]
        rows.append(row)
    return rows


# ---- tables ---------------------------------------------------------------------------------------
def _f(x, digits=1) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def floor_table(rows: list[dict]) -> str:
    head = " | ".join(f"{a}: RMSE, median abs, bias L / R, slope, intercept, residual" for a in FOCUS)
    L = [f"| clip | cameras | {head} |", "|---|---|" + "---|" * len(FOCUS)]
    for r in rows:
        cells = []
        for a in FOCUS:
            e = r[a]
            cells.append(f"{_f(e['rmse'])}, {_f(e['median_abs'])}, {' / '.join(_f(b) for b in e['bias'])}, "
                         f"{_f(e['slope'], 2)}, {_f(e['intercept'])}, {_f(e['residual'])}")
        L.append(f"| {r['clip']} | {r['cameras']} | " + " | ".join(cells) + " |")
    return "\n".join(L)


def model_table(fit: dict, rows: list[dict]) -> str:
    L = ["Offsets fitted on the walk's four cameras (upper-arm lengths; the arm's frames: along, bend, normal):", ""]
    for n, f in fit.items():
        L.append(f"- {n}: mean ({', '.join(f'{v:+.3f}' for v in f['mean'])}), "
                 f"sd ({', '.join(f'{v:.3f}' for v in f['sd'])}), {f['frames']} arm-frames")
    L += ["", "| clip | cameras | elbow flexion RMSE °: landmarks | elbow moved | shoulder, elbow, wrist moved |",
          "|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['clip']}{' (fit)' if r['clip'] == FIT_CLIP else ' (held out)'} | {r['cameras']} | "
                 f"{_f(r['raw'])} | {_f(r['elbow'])} | {_f(r['all'])} |")
    return "\n".join(L)


def stage_table(rows: list[dict], angle: str) -> str:
    names = ["plain DLT", *(n for n, _ in FULL_STAGES), "BVH"]
    L = [f"| clip | pair | {' | '.join(names)} |", "|---|---|" + "---|" * len(names)]
    for r in rows:
        pair = r["pair"] if r["scored"] else f"*{r['pair']}*"
        L.append(f"| {r['clip']} | {pair} | " + " | ".join(_f(v) for v in r[angle]) + " |")
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--render", type=Path, default=RENDER)
    ap.add_argument("--json", type=Path, help="a bench/truth.py --json run: its angles stage by stage")
    args = ap.parse_args(argv)
    if not (args.render / FIT_CLIP / "mediapipe").is_dir():
        print(f"bench/angles.py: no precomputed landmarks in {args.render / FIT_CLIP / 'mediapipe'}", file=sys.stderr)
        return 2
    print("### The landmarks' floor: a plain DLT of the precomputed landmarks\n")
    print(floor_table(floor_rows(args.render)))
    print("\n### A joint-centre model of the arm (fitted on the walk)\n")
    print(model_table(*model_rows(args.render)))
    if args.json:
        rows = stage_rows(json.loads(args.json.read_text()))
        if not rows:
            print(f"bench/angles.py: {args.json} has no angles stage by stage (a bench/truth.py run of this "
                  "version: rows' angles_stages)", file=sys.stderr)
            return 2
        for a in FOCUS:
            print(f"\n### {a} RMSE °, stage by stage\n")
            print(stage_table(rows, a))
    return 0


if __name__ == "__main__":
    sys.exit(main())
