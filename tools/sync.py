"""Synchronise videos from the person's motion: each video's time offset against the first.

    python -m tools.sync --video cam01=A.mp4 --video cam02=B.mp4 [--video cam03=C.mp4 ...] \\
        [--out sync.json] [--max-offset 2] [--frames N]

MediaPipe finds the person's keypoints in every video (tools.calibrate.detect_tracks, the path
`tools.calibrate refine` uses), and motion.capture.sync.offsets_of_take finds the offsets at which
every two views' keypoints fit one epipolar geometry, to a fraction of a frame (videos of
different frame rates too), each camera against the first (through the others where it never sees
the person with the first) and every other pair checked against them. A motion that repeats (a walk: a stride later fits
about as well) is said, with the other offsets, and the one pairing the most frames taken. It prints each offset (seconds and the
reference's frames) and its confidence, and writes

    {"reference": "cam01", "offsets_s": {"cam02": x}, "confidence": {"cam02": c}, "videos": {...}}

where x is the time of an event in cam02's video minus the time of the same event in cam01's
(cam02 started 0.2 s late: x = -0.2). The capture node takes it (`--set capture.sync=sync.json`)
and pairs frames by corrected time. A video without a person, a person standing still or an
offset whose confidence is below --min-confidence (videos of different scenes) is refused with
the reason and no file is written.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tools.calibrate import ToolError, detect_tracks, parse_videos


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.sync", description=__doc__.split("\n\n")[0])
    p.add_argument("--video", action="append", default=[], metavar="CAMERA=FILE",
                   help="a camera's video (repeatable, 2 or more; the first is the reference)")
    p.add_argument("--out", help="the sync JSON to write (default: print only)")
    p.add_argument("--max-offset", type=float, default=2.0, dest="max_offset", help="largest offset sought, s")
    p.add_argument("--frames", type=int, default=0, help="use the first N frames of each video (default: all)")
    p.add_argument("--min-visibility", type=float, default=0.5, dest="min_visibility",
                   help="keypoints below this MediaPipe visibility are not used (default 0.5)")
    p.add_argument("--min-confidence", type=float, default=MIN_CONFIDENCE, dest="min_confidence",
                   help=f"refuse an offset below this confidence (default {MIN_CONFIDENCE})")
    args = p.parse_args(argv)
    try:
        return run(args)
    except (ToolError, ValueError, OSError) as exc:
        print(f"sync: error: {exc}", file=sys.stderr)
        return 2


# Below this the best offset is hardly better than another one far from it (chosen on the demo's
# tuning pairs cam01 + cam02 and cam03 + cam04: bench/RESULTS.md "No equipment").
MIN_CONFIDENCE = 0.1


def run(args) -> int:
    from media.recordings import video_rate
    from motion.capture.sync import SyncError, format_sync, offsets_of_tracks

    videos = parse_videos(args.video)
    if len(videos) < 2:
        raise ToolError(f"give 2 or more videos (--video CAMERA=FILE), got {len(videos)}")
    if not (args.max_offset > 0):
        raise ToolError(f"--max-offset must be positive seconds, got {args.max_offset}")
    for name, video in videos.items():
        if not Path(video).is_file():
            raise ToolError(f"--video {name}={video}: file not found")
    rates = {name: video_rate(video) for name, video in videos.items()}
    tracks = detect_tracks(videos, args.frames, args.min_visibility)
    names = list(videos)
    ref = names[0]
    try:
        take = offsets_of_tracks([(tracks[n].keypoints_px, tracks[n].keypoints_conf) for n in names],
                                 [rates[n] for n in names], names, args.min_visibility, args.max_offset,
                                 labels=[f"{n} ({videos[n]})" for n in names])
    except SyncError as exc:
        raise ToolError(str(exc)) from None
    for name in names[1:]:
        off = take.offsets_s[name]
        est = take.pairs.get((ref, name))
        fit = (f", epipolar error {est.error_px:.1f} px over {est.overlap_s:.2f} s with {ref}" if est is not None
               else f" (through the other cameras: {ref} and {name} never see the person together)")
        print(f"{name}: offset {off:+.4f} s ({off * rates[ref]:+.2f} frames of {ref}), "
              f"confidence {take.confidence[name]:.2f}{fit}")
        if name in take.ambiguous:
            alts = ", ".join(f"{a:+.3f} s ({px:.1f} px over {ov:.2f} s)" for a, px, ov in
                             zip(est.alternatives_s, est.alternatives_px, est.alternatives_overlap_s))
            print(f"{name}: the motion repeats: {alts} fit nearly as well; taken the one that pairs "
                  f"the most frames (the cameras started and stopped closest together). If they were started "
                  f"further apart than that, the right offset may be one of the others")
        if take.confidence[name] < args.min_confidence:
            raise ToolError(f"{videos[name]}: no offset within ±{args.max_offset:g} s fits {videos[ref]} clearly better "
                            f"than the others (confidence {take.confidence[name]:.2f} < {args.min_confidence:g}): the "
                            "videos may show different scenes or moments, or the person barely moves")
    if len(names) > 2:
        worst = max(take.residual_frames.items(), key=lambda kv: abs(kv[1]), default=None)
        if worst is not None:
            print(f"pairs: {len(take.residual_frames)} checked; the largest disagreement with these offsets "
                  f"{worst[1]:+.2f} frames ({worst[0][0]} + {worst[0][1]})")
    for (a, b), why in take.dropped.items():
        print(f"pair {a} + {b} not checked: {why}")
    if args.out:
        Path(args.out).write_text(format_sync(ref, {n: take.offsets_s[n] for n in names[1:]}, take.confidence, videos))
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
