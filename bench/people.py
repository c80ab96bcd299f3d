"""Benchmark: following one actor among people (motion.capture.people) on the demo and on composited takes.

Takes (../shared/data/pose2sim_demo, 100 frames at 60 fps; media.composite):
- `cam01+cam02`: the demo itself; both cameras see a woman standing at the back of the room;
- `cam01|cam03 + cam02|cam04`: each view with another camera's frames pasted to its right (the same
  actor from elsewhere: a second, larger person, as central as the actor on the wide canvas, whom
  the other view does not see there); the calibration widened to the canvas;
- `cam03|cam01 + cam04|cam02`: the same the other way (cam01 and cam02 bring the woman too);
- `cam01|mirror + cam02|mirror`: each view beside its own mirror image (a bystander who moves as
  the actor does).

The truth per frame: the actor is the person in the take's own (left) part of the canvas whose box
overlaps MediaPipe's single person on the take's own video (which follows the actor there).

Per take: the share of frames where the actor is followed (ActorFollower status `actor` with the
actor's boxes in both views), frames lost / ambiguous / not chosen, the bystander-as-actor count
(frames followed whose person is not the actor in either view: target 0); what the single-person
detector (motion.capture.pose.PoseDetector, the graph's default) takes on the same canvases: frames
where it follows someone else than the actor in at least one view; and the cost per frame of the
people detector against the single-person one, both timed on the same frames in the same process
(interleaved, so they see the same load; the ratio is what counts), with its pose runs on crops a
frame (besides the whole image's, which is the single-person detector's own run).

    python bench/people.py            # prints the table
    python bench/people.py --write    # ... and writes the "People" section of bench/RESULTS.md
"""
from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.video import DEMO, demo_cameras, demo_missing  # noqa: E402

SECTION = "People"
# (name, left camera, what is pasted beside it, right camera, what is pasted beside it); None: nothing
TAKES = (("cam01+cam02 (the demo's bystander)", "cam01", None, "cam02", None),
         ("cam01|cam03 + cam02|cam04", "cam01", "cam03", "cam02", "cam04"),
         ("cam03|cam01 + cam04|cam02", "cam03", "cam01", "cam04", "cam02"),
         ("cam01|mirror + cam02|mirror", "cam01", "mirror", "cam02", "mirror"))


def _canvas(demo: Path, camera: str, beside, frames: int):
    from media.composite import read_frames, side_by_side

    own = read_frames(demo / "videos" / f"{camera}.mp4", frames)
    if beside is None:
        return own
    other = read_frames(demo / "videos" / f"{camera}.mp4", frames, flip=True) if beside == "mirror" else \
        read_frames(demo / "videos" / f"{beside}.mp4", frames)
    return [side_by_side(a, b) for a, b in zip(own, other)]


def detect(job):
    """One view of a take: people and single-person detections on the canvas, timed frame by frame
    (interleaved), and the single person on the camera's own video (the truth's actor)."""
    demo, camera, beside, frames = job
    from media.composite import read_frames
    from motion.capture.people import PeopleDetector, ViewPeople
    from motion.capture.pose import PoseDetector, detect_images

    images = _canvas(Path(demo), camera, beside, frames)
    people, single, t_people, t_single = [], [], [], []
    with PeopleDetector() as pd, PoseDetector() as sd:
        for img in images:
            t0 = time.perf_counter()
            people.append(ViewPeople.of(pd.detect(img), img.shape[1], img.shape[0]))
            t1 = time.perf_counter()
            r = sd.detect(img)
            t2 = time.perf_counter()
            single.append(r.keypoints_px)
            t_people.append(t1 - t0)
            t_single.append(t2 - t1)
        poses = pd.poses
    own = images if beside is None else read_frames(Path(demo) / "videos" / f"{camera}.mp4", frames)
    truth = detect_images(own).keypoints_px if beside is not None else np.stack(single)
    return {"people": people, "single": np.stack(single), "truth": truth, "t_people": np.array(t_people),
            "t_single": np.array(t_single), "poses": poses, "width": images[0].shape[1],
            "own_width": own[0].shape[1]}


def _box(kpx):
    ok = np.isfinite(kpx).all(-1)
    if not ok.any():
        return None
    return np.r_[kpx[ok].min(0), kpx[ok].max(0)]


def _overlap(a, b) -> float:
    if a is None or b is None:
        return 0.0
    x0, y0 = np.maximum(a[:2], b[:2])
    x1, y1 = np.minimum(a[2:], b[2:])
    inter = max(0, x1 - x0) * max(0, y1 - y0)
    return inter / max(1e-9, min(np.prod(a[2:] - a[:2]), np.prod(b[2:] - b[:2])))


def _is_actor(box, truth_kpx, own_width) -> bool:
    """The box is the actor's: within the take's own part and over the truth's box."""
    return box is not None and box[2] <= own_width + 1 and _overlap(box, _box(truth_kpx)) > 0.5


def score(demo: Path, take, views) -> dict:
    from motion.capture.people import ACTOR, ActorFollower
    from media.composite import widened_camera

    name, lcam, _, rcam, _ = take
    group, _ = demo_cameras(demo, (lcam, rcam))
    L, R = views
    group = group.with_cameras([widened_camera(c, v["width"]) for c, v in zip(group.cameras, views)])
    f = ActorFollower(group)
    T = len(L["people"])
    followed = bystander = single_wrong = 0
    # As nodes/triangulate follows: the actor chosen over the first frames (hold), then frame by frame.
    choices = [got for t in range(T) for got in f.hold(t, L["people"][t], R["people"][t])] + f.release()
    for t, c in choices:
        if c.status == ACTOR:
            ok = _is_actor(L["people"][t].boxes[c.left], L["truth"][t], L["own_width"]) and \
                _is_actor(R["people"][t].boxes[c.right], R["truth"][t], R["own_width"])
            followed += ok
            bystander += not ok
        single_wrong += not (_is_actor(_box(L["single"][t]), L["truth"][t], L["own_width"])
                             and _is_actor(_box(R["single"][t]), R["truth"][t], R["own_width"]))
    tp = np.r_[L["t_people"], R["t_people"]]
    ts = np.r_[L["t_single"], R["t_single"]]
    return {"take": name, "frames": T, "followed": followed, "bystander": bystander, "counts": dict(f.counts),
            "bystanders": len(f.bystanders), "single_wrong": single_wrong,
            "people_found": np.mean([len(p) for p in L["people"] + R["people"]]),
            "ms_people": 1000 * np.median(tp), "ms_single": 1000 * np.median(ts),
            "ratio": float(np.median(tp) / np.median(ts)), "poses": (L["poses"] + R["poses"]) / (2 * T),
            "listing": f.listing}


def format_section(rows, meta) -> str:
    lines = [f"## {SECTION}", "",
             f"`python bench/people.py --write` on {meta['date']}, {meta['machine']}; load average "
             f"{meta['load']} at the start (anything else running shares the machine: the times are ratios within "
             f"this run, the people and single-person detectors interleaved frame by frame on the same images).",
             "", "Following one actor among people (motion.capture.people: PeopleDetector in each view, "
             "view_pairs + ActorFollower at their defaults, which were set on the synthetic tests and the "
             "demo's cam01+cam02; the composited takes were not used to choose them). Followed: frames "
             "whose followed person is the actor in both views; bystander: frames followed whose person "
             "is not (target 0); single-person wrong: frames where MediaPipe's one person (the graph's "
             "default detector) is not the actor in at least one view (0 on the demo take by construction: "
             "there it is the truth).", "",
             "| take | frames | followed | lost | ambiguous | not chosen | bystander as actor | bystanders seen | "
             "single-person wrong | people / view | ms / frame people | ms / frame single | ratio | crop pose runs / frame |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        c = r["counts"]
        lines.append(f"| {r['take']} | {r['frames']} | {r['followed']} ({100 * r['followed'] / r['frames']:.0f} %) | "
                     f"{c['lost']} | {c['ambiguous']} | {c['not chosen yet']} | {r['bystander']} | {r['bystanders']} | "
                     f"{r['single_wrong']} | {r['people_found']:.1f} | {r['ms_people']:.0f} | {r['ms_single']:.0f} | "
                     f"{r['ratio']:.1f}x | {r['poses']:.2f} |")
    lines += ["", "Found at the start (the list `triangulate.person` indexes):", ""]
    lines += [f"- {r['take']}: {r['listing']}" for r in rows]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md")
    ap.add_argument("--demo", default=str(DEMO), help="the pose2sim_demo folder")
    ap.add_argument("--frames", type=int, default=100, help="frames of each take (default 100, all)")
    ap.add_argument("--takes", type=int, default=len(TAKES), help="how many of the takes (default all)")
    a = ap.parse_args(argv)
    demo = Path(a.demo)
    if demo_missing(demo, "bench/people.py"):
        return 2
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    takes = TAKES[:a.takes]
    jobs = [(str(demo), cam, beside, a.frames) for t in takes for cam, beside in ((t[1], t[2]), (t[3], t[4]))]
    with ProcessPoolExecutor(2) as ex:        # one process per view, as the graph's two detectors
        done = list(ex.map(detect, jobs))
    rows = [score(demo, t, done[2 * i:2 * i + 2]) for i, t in enumerate(takes)]
    meta = {"date": datetime.datetime.now().strftime("%Y-%m-%d %H:%M"), "load": load,
            "machine": results.machine("mediapipe 0.10.21")}
    results.print_and_write(SECTION, format_section(rows, meta), a.write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
