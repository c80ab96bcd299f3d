"""Where the character's bone lengths go wrong (issue #25): a bench over bench.truth's kept runs.

The character's bones are the take's median of each bone's per-frame length (the scaler's
motion.body.full.estimate_full_body over the scaler's points; the limbs already held at the
triangulate stage's own take median, motion.capture.pose.bone_lengths). A per-frame length of two
noisy points is biased long (E|v + n| > |v|), so the question is how much of each bone's error is
the noise's share and how much the points' own offset. For every run of a `bench.truth --work`
folder (its logged detections and stages), each bone of motion.body.lengths.BONES against the
truth's median length (%):

- `DLT`: the median over the take of the plain two-view DLT of the detector's landmarks (15 px gate);
- `triangulate`, `scaler`: the same of those stages' points (`scaler` is what the character gets);
- `offset only`: the truth's bone with the two ends' median offsets in the body's frame added (the
  bench's per-joint offset): what the points' placement alone makes of the length;
- `scatter only`: the truth's bone with the ends' errors less those offsets: the noise's share;
- the estimators tried on the scaler's points: `smoothed W` (each frame's bone vector averaged over
  W frames centred on it, then its length, the median over the take) and `scatter subtracted`
  (sqrt(median^2 - 2 s^2), s the per-frame lengths' MAD scatter: the two components square to the
  bone that lengthen it).

    python bench/bone_bias.py --work /tmp/bones/base [--work /tmp/bones/based]

bench/RESULTS.md "Bone lengths: the noise's share and the points' offset (issue #25)".
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.renders import RENDER  # noqa: E402
from bench.truth import (_I, _blocks, body_frames, detection_topics, detector_views, load_truth,  # noqa: E402
                         stage_points)
from motion.body.lengths import BONES  # noqa: E402
from motion.body.model import rotation_about_y  # noqa: E402
from motion.capture.multiview import load_camera_group  # noqa: E402

MAD_SIGMA = 1.4826     # a normal scatter's sigma per unit of median absolute deviation
WINDOWS = (5, 9)


def median_length(v: np.ndarray) -> float:
    """The median over the frames seen of the bone vectors' (T, 3) lengths (the estimate as it is)."""
    L = np.linalg.norm(v, axis=-1)
    return float(np.median(L[np.isfinite(L)]))


def smoothed_length(v: np.ndarray, window: int) -> float:
    """The median over the take of the length of each frame's bone vector averaged over `window`
    frames centred on it (only where all of them are seen): zero-mean scatter averages out of the
    vector before its length is taken."""
    h = window // 2
    lengths = [np.linalg.norm(v[t - h:t + h + 1].mean(axis=0)) for t in range(h, len(v) - h)
               if np.isfinite(v[t - h:t + h + 1]).all()]
    return float(np.median(lengths)) if lengths else float("nan")


def scatter_subtracted_length(v: np.ndarray) -> float:
    """sqrt(median^2 - 2 s^2) of the per-frame lengths (s: their MAD scatter, taken as each noise
    component's; the two square to the bone lengthen it), at least half the median."""
    L = np.linalg.norm(v, axis=-1)
    L = L[np.isfinite(L)]
    m = float(np.median(L))
    s = MAD_SIGMA * float(np.median(np.abs(L - m)))
    return float(np.sqrt(max(m * m - 2 * s * s, 0.25 * m * m)))


def offset_and_scatter(points: np.ndarray, truth: np.ndarray, a: int, b: int) -> tuple[float, float]:
    """(offset only, scatter only) lengths of bone a-b (m): the truth's bone plus the ends' median
    errors in the body's frame (body_frames), and the truth's bone plus what is left of the errors."""
    F = body_frames(truth)
    err = np.einsum("tij,tpi->tpj", F, points - truth)
    offset = np.einsum("tij,pj->tpi", F, np.nanmedian(err, axis=0))
    vt = truth[:, b] - truth[:, a]
    vo = vt + offset[:, b] - offset[:, a]
    vs = vt + (points[:, b] - points[:, a]) - vo
    seen = np.isfinite(points[:, [a, b]]).all(axis=(1, 2))
    return median_length(vo[seen]), median_length(vs)


def run_rows(work: Path, tag: str) -> list[dict]:
    """Each bone's figures (% of the truth's median length) for one kept run `tag` (clip_camA_camB)."""
    clip, *pair = tag.split("_")
    truth = load_truth(RENDER / clip)
    T = len(truth)
    det, log = work / f"{tag}_video_detections.mcap", work / f"{tag}_video_stages.mcap"
    blocks = _blocks(det, detection_topics(pair))
    px, _ = detector_views([blocks[t] for t in detection_topics(pair)], T)
    tri = load_camera_group(RENDER / clip / "calib.yaml", pair).triangulate(px, None, max_reprojection_px=15.0)
    stages = {"DLT": np.where(tri.valid[..., None], tri.points, np.nan)[:, :13]}
    for name in ("triangulate", "scaler"):
        topic = f"{name}/keypoints"
        stages[name] = stage_points(_blocks(log, [topic])[topic], T, 13)[0]
    # the scaler's points are turned by its heading: lengths do not see it, the offsets do
    summary = json.loads((work / f"{tag}_video_stages" / "summary.json").read_text())
    scaled = (stages["scaler"] / (summary.get("scale") or 1.0)) @ rotation_about_y(summary.get("heading_deg") or 0.0)
    rows = []
    for name, pa, pb, _ in BONES:
        a, b = _I[pa], _I[pb]
        ref = median_length(truth[:, b] - truth[:, a])
        v = scaled[:, b] - scaled[:, a]
        fig = {k: median_length(p[:, b] - p[:, a]) for k, p in stages.items()}
        fig["offset only"], fig["scatter only"] = offset_and_scatter(scaled, truth[:, :13], a, b)
        for w in WINDOWS:
            fig[f"smoothed {w}"] = smoothed_length(v, w)
        fig["scatter subtracted"] = scatter_subtracted_length(v)
        rows.append({"bone": name, **{k: 100.0 * (x / ref - 1.0) for k, x in fig.items()}})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--work", type=Path, action="append", required=True, help="a bench.truth --work folder")
    args = ap.parse_args(argv)
    for work in args.work:
        for log in sorted(work.glob("*_video_stages.mcap")):
            tag = log.name[: -len("_video_stages.mcap")]
            if not (work / f"{tag}_video_stages" / "summary.json").exists():
                print(f"{tag}: no summary.json in {work} (the run did not finish): left out", file=sys.stderr)
                continue
            rows = run_rows(work, tag)
            cols = [k for k in rows[0] if k != "bone"]
            print(f"\n{tag.replace('_', ' ', 1).replace('_', '+')}\n\n| bone | " + " | ".join(cols) + " |")
            print("|---" * (len(cols) + 1) + "|")
            for r in rows:
                print(f"| {r['bone']} | " + " | ".join(f"{r[k]:+.1f}" for k in cols) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
