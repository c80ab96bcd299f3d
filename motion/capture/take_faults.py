"""Faults of a take found in what its cameras delivered (issue #17): runs of frames one camera
gave no frame or no person for while the take went on, frames neither camera saw a person in, and
why no frame could be triangulated. Pure functions over per-frame arrays; the triangulate node
names the files and cameras and reports them (bus.node.Node.fault).

    frame_runs(frames, mask) -> [(first, last)]      runs of consecutive frame indices where mask
    view_faults(frames, left, right, names) -> [str] one sentence per run: left / right (N,) hold
                                                     a camera's whole-view reason per frame ("" when
                                                     it gave a person), names = (left's, right's)
    views_faults(frames, views, names) -> [str]      the same for three or more cameras (views (V, N))
    commonest_reasons(counts, n) -> str              "right: no person 60, ..." of a {reason: count}
"""
from __future__ import annotations

import numpy as np

__all__ = ["frame_runs", "view_faults", "views_faults", "commonest_reasons", "runs_text"]


def frame_runs(frames, mask) -> list[tuple[int, int]]:
    """(first, last) frame indices of each run of `mask` over `frames` (sorted, consecutive
    indices join a run; a gap in the indices ends it)."""
    frames = np.asarray(frames, dtype=np.int64)
    mask = np.asarray(mask, dtype=bool)
    runs = []
    for f, m in zip(frames, mask):
        if m and runs and runs[-1][1] == f - 1:
            runs[-1][1] = int(f)
        elif m:
            runs.append([int(f), int(f)])
    return [tuple(r) for r in runs]


def runs_text(runs) -> str:
    """'frames 40-49, 60 (11 frames)' ('frame 60 (1 frame)') for the frames of the runs."""
    n = sum(b - a + 1 for a, b in runs)
    return (f"frame{'s' if n != 1 else ''} " + ", ".join(f"{a}-{b}" if b > a else f"{a}" for a, b in runs)
            + f" ({n} frame{'s' if n != 1 else ''})")


def view_faults(frames, left, right, names=("left camera", "right camera")) -> list[str]:
    """One sentence per fault: a camera that gave no frame or no person in frames the other camera
    gave a person in (dropped, damaged or blocked frames, a detector down), and frames neither gave
    a person in (the person left the view) when there are frames with a person too."""
    left, right = np.asarray(left, dtype=object), np.asarray(right, dtype=object)
    lost = (left != "") & (right != "")
    out = []
    if lost.any() and not lost.all():
        out.append(f"no person in either camera, {names[0]} and {names[1]}, in "
                   f"{runs_text(frame_runs(frames, lost))} (the person left the view, or both cameras lost them)")
    for mine, other, name in ((left, right, names[0]), (right, left, names[1])):
        for why in dict.fromkeys(mine[(mine != "") & (other == "")]):
            runs = frame_runs(frames, (mine == why) & (other == ""))
            out.append(f"{name}: {why} in {runs_text(runs)} while the other camera saw the person")
    return out


def views_faults(frames, views, names) -> list[str]:
    """`view_faults` of three or more cameras: views (V, N) each camera's whole-view reason per
    frame ("" when it gave a person), names (V,). A camera that gave no frame or no person while
    another camera saw the person (its video ended, its detector down: the take goes on with the
    cameras left), and frames no camera gave a person in."""
    views = np.asarray(views, dtype=object).reshape(len(names), -1)
    lost = (views != "").all(axis=0)
    out = []
    if lost.any() and not lost.all():
        out.append(f"no person in any camera, {', '.join(names)}, in {runs_text(frame_runs(frames, lost))} "
                   "(the person left the view, or every camera lost them)")
    for v, name in enumerate(names):
        mine = views[v]
        others_saw = (np.delete(views, v, axis=0) == "").any(axis=0)
        for why in dict.fromkeys(mine[(mine != "") & others_saw]):
            runs = frame_runs(frames, (mine == why) & others_saw)
            out.append(f"{name}: {why} in {runs_text(runs)} while other cameras saw the person")
    return out


def commonest_reasons(counts: dict, n: int = 3) -> str:
    """The `n` commonest of {reason: count}, most first: 'right: no person 60, no partner frame 3'."""
    top = sorted(((v, k) for k, v in counts.items() if v), reverse=True)[:n]
    return ", ".join(f"{k} {v}" for v, k in top) or "no reason recorded"
