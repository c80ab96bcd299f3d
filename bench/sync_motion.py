"""Benchmark of `capture.sync=motion` with N videos: the capture's own estimate against the truth.

The capture node (nodes/stereo_capture.py, `videos` with `sync: motion`) runs MediaPipe over the
first `sync_warmup_s` of every video (motion.capture.pose.detect_video) and estimates every
camera's offset from every pair of cameras (motion.capture.sync.offsets_of_tracks, as tools.sync
does). This runs the same detector over each render's unsync/ videos (cameras started 0, 7, 3, 12
frames late: unsync/offsets.json) once, takes the first warm-up frames of each track (the detector
in video mode is causal: the first frames' keypoints are those a shorter run gives) and scores the
offsets for each warm-up and set of cameras: each camera's error in frames (estimate minus truth,
against the first camera), and whether the frames the capture skips at the start (the offsets
rounded to frames) are the true ones. Nothing was tuned here: the sync settings are
motion.capture.sync's (chosen on the walk's landmarks, bench/RESULTS.md "No equipment").

    python bench/sync_motion.py            # prints the figures
    python bench/sync_motion.py --write    # ... and writes its section of bench/RESULTS.md
"""
from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.renders import CAMERAS, FPS, RENDER, unsync_offsets  # noqa: E402

SECTION = "Sync from motion over N cameras in the graph (issue #26)"
CLIPS = ("walk", "dance")
WARMUPS_S = (2.0, 3.0, 4.0)
CAMERA_SETS = (CAMERAS[:3], CAMERAS[1:], CAMERAS)


def tracks_of(clip: str) -> dict:
    """{camera: (keypoints px, confidences, rate)} of the clip's unsync videos, every frame."""
    from media.recordings import video_rate
    from motion.capture.pose import detect_video

    out = {}
    for cam in CAMERAS:
        path = RENDER / clip / "unsync" / f"{cam}.mp4"
        t = detect_video(str(path))
        out[cam] = (t.keypoints_px, t.keypoints_conf, video_rate(str(path)))
    return out


def score(clip: str, tracks: dict) -> list[dict]:
    from motion.capture.sync import SyncError, offsets_of_tracks

    late = unsync_offsets(clip)
    rows = []
    for warm in WARMUPS_S:
        for cams in CAMERA_SETS:
            n = [int(round(warm * tracks[c][2])) for c in cams]
            row = {"clip": clip, "warmup": warm, "cameras": cams}
            try:
                take = offsets_of_tracks([(tracks[c][0][:k], tracks[c][1][:k]) for c, k in zip(cams, n)],
                                         [tracks[c][2] for c in cams], list(cams), max_offset_s=min(2.0, 0.5 * warm))
            except SyncError as e:
                rows.append(dict(row, refused=str(e)))
                continue
            # truth: camera frame i = scene frame i + late, so an event is late/FPS s earlier in it
            err = {c: (take.offsets_s[c] + (late[c] - late[cams[0]]) / FPS) * FPS for c in cams[1:]}
            low = min(take.offsets_s.values())
            skipped = {c: int(round((o - low) * FPS)) for c, o in take.offsets_s.items()}
            first = max(late[c] for c in cams)
            rows.append(dict(row, errors=err, confidence=dict(take.confidence),
                             skipped_right=all(skipped[c] == first - late[c] for c in cams),
                             worst_check=max((abs(v) for v in take.residual_frames.values()), default=float("nan"))))
    return rows


def format_section(r: dict) -> str:
    lines = [f"## {SECTION}", "",
             f"`python bench/sync_motion.py --write` ({r['date']}, {r['machine']}; {r['seconds']:.0f} s; load average "
             f"{r['load'][0]:.1f} at the start, {r['load'][1]:.1f} at the end). The capture's `sync: motion` path with "
             "`videos` (MediaPipe over the first sync_warmup_s of each of ../shared/data/render's unsync/ videos, "
             "motion.capture.sync.offsets_of_tracks over every pair of cameras) against unsync/offsets.json. Errors "
             "in frames of 1/30 s (estimate minus truth, each camera against the set's first); 'start' says whether "
             "the frames the capture skips at each video's start (the offsets rounded) are the true ones. Nothing "
             "tuned here (the sync settings were chosen on the walk's landmarks; the dance is held out).", "",
             "| clip | warm-up (s) | cameras | errors (frames) | confidence | largest pair check (frames) | start |",
             "|---|---:|---|---|---|---:|---|"]
    for row in r["rows"]:
        cams = "+".join(row["cameras"])
        if "refused" in row:
            lines.append(f"| {row['clip']} | {row['warmup']:g} | {cams} | refused: {row['refused']} | | | no |")
            continue
        lines.append(f"| {row['clip']} | {row['warmup']:g} | {cams} | "
                     + ", ".join(f"{c} {e:+.2f}" for c, e in row["errors"].items()) + " | "
                     + ", ".join(f"{c} {v:.2f}" for c, v in row["confidence"].items())
                     + f" | {row['worst_check']:.2f} | {'**right**' if row['skipped_right'] else '**wrong**'} |")
    right = [row for row in r["rows"] if row.get("skipped_right")]
    lines += ["", f"{len(right)} of {len(r['rows'])} estimates start every video at the right frame."]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md")
    a = ap.parse_args(argv)
    if not all((RENDER / c / "unsync" / "cam4.mp4").is_file() for c in CLIPS):
        print(f"the renders' unsync videos are not under {RENDER}", file=sys.stderr)
        return 2
    t0, load0 = time.perf_counter(), os.getloadavg()[0]
    rows = []
    for clip in CLIPS:
        rows += score(clip, tracks_of(clip))
        print(f"{clip}: done", flush=True)
    r = {"date": datetime.datetime.now().strftime("%Y-%m-%d %H:%M"), "machine": results.machine(),
         "seconds": time.perf_counter() - t0, "load": (load0, os.getloadavg()[0]), "rows": rows}
    results.print_and_write(SECTION, format_section(r), a.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
