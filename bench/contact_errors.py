"""Benchmark of where the foot contacts' errors are (issue #27): frame by frame against the truth's.

Inputs (MediaPipe's ankles, heels and foot indices of the renders, ../shared/data/render walk and
dance, the pairs cam1+cam2 and cam3+cam4):

- "graph": contacts.csv's own inputs (bench.soles.sink_inputs: effectors.csv's ankles, the heels and
  toes of lengths/keypoints) from graphs/video.yaml's stages fed logged detections (`--detections`,
  the soles bench's whole runs: bench.truth.replay_stages, `floor: calibration`, the true calibration);
- "direct": the precomputed landmarks (mediapipe/camK.npy) triangulated with the true cameras and
  put through the outlier and spline stages (bench.contacts.mediapipe_points), no graph.

The truth's contacts: a heel or toe sole vertex within 5 cm of the floor and slower than 0.5 m/s over
+-1 frame (bench.contacts.render_truth). Per rule (RULES) and input:

- per-frame precision, recall, F1 (the target: F1 >= 0.95), and the same with a +-1 frame tolerance
  (a found frame counts as right where the truth has a contact within a frame of it, a truth frame as
  found where a found contact is within a frame of it): what is left beside boundary timing;
- each wrong frame by what it is (error_kinds): a found contact running past the truth's lift-off or
  starting before its landing, the truth's own short gaps (<= 2 frames) inside a stance bridged, a
  longer truth gap (a lift or slide) missed, a false stance, and the other way round;
- the ceiling: the truth with its own <= 2 frame gaps closed (what a rule that closes gaps, as every
  hysteresis does, can reach with every other frame right), and (`--ceiling`) the best F1 the rule
  family's grid reaches on each clip by itself (chosen on that clip: a bound, not a setting).

What was chosen where: MEDIAPIPE_SETTINGS (the current rule) on the graph's walk (bench/soles.py
--tune); `--tune` here picks the fitted-speed candidate's thresholds on the graph's walk pairs;
the dance and the direct inputs are reported, not tuned on.

    python bench/contact_errors.py --detections /work/notes/det/soles_det --work DIR        # prints the section
    python bench/contact_errors.py --work DIR --reuse --write                                 # ... reusing DIR's replays; writes it
    python bench/contact_errors.py --work DIR --reuse --tune                                  # the candidate's grid on the walk
    python bench/contact_errors.py --work DIR --reuse --ceiling --json c.json                 # + the per-clip ceilings
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime
import itertools
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.contacts import mediapipe_points, render_points, render_truth  # noqa: E402
from bench.renders import FPS, RENDER  # noqa: E402
from motion.body.contacts import (MEDIAPIPE_SETTINGS, ContactError, ContactSettings, contact_scores,  # noqa: E402
                                  contact_stretches, foot_contacts)

SECTION = "Contacts: where the errors are (issue #27)"
CLIPS = ("walk", "dance")
PAIRS = (("cam1", "cam2"), ("cam3", "cam4"))
TUNING_CLIP = "walk"
SOURCES = ("graph", "direct")
# The rules compared: the current one (MEDIAPIPE_SETTINGS: the chord over 0.133 s, 0.8 / 0.9 m/s) and
# the fitted-speed candidate (the slope through every seen sample of 0.267 s, the truth's 0.5 m/s
# strict, 0.7 loose: `--tune`'s pick on the graph's walk).
RULES = {"current": MEDIAPIPE_SETTINGS,
         "fitted speed": ContactSettings(speed_on_m_s=0.5, height_on_m=0.02, speed_off_m_s=0.7, height_off_m=0.04,
                                         min_contact_s=0.10, min_gap_s=0.10, speed_window_s=0.267, speed_fit=True)}
SHORT_GAP = 2      # frames: a truth gap this short inside a stance is its own (a vertex jumping on impact)
KINDS = ("late lift-off", "early landing", "short truth gap bridged", "lift or slide missed", "false stance",
         "early lift-off", "late landing", "stance split", "stance missed")


def tolerant_scores(found, truth, frames: int = 1) -> dict:
    """Precision, recall and F1 with a tolerance of `frames`: a found frame is right where the truth has
    a contact within `frames` of it (same foot), a truth frame found where a found contact is."""
    f, t = np.asarray(found, bool), np.asarray(truth, bool)

    def near(m):
        out = m.copy()
        for k in range(1, frames + 1):
            out[k:] |= m[:-k]
            out[:-k] |= m[k:]
        return out

    p = float((f & near(t)).sum() / f.sum()) if f.sum() else 1.0
    r = float((t & near(f)).sum() / t.sum()) if t.sum() else 1.0
    return {"precision": p, "recall": r, "f1": 2 * p * r / (p + r) if p + r else 0.0}


def error_kinds(found, truth, short_gap: int = SHORT_GAP) -> dict:
    """{kind: [left frames, right frames]} of the wrong frames (N, 2): each run of found-not-true
    frames by what borders it in the truth (a contact before it: late lift-off; after it: early
    landing; both: a truth gap bridged, short (<= short_gap frames, the truth's own) or a lift or slide
    missed; neither: a false stance), each run of true-not-found frames by what borders it in the found
    contacts (early lift-off, late landing, stance split, stance missed)."""
    f, t = np.asarray(found, bool), np.asarray(truth, bool)
    n = len(f)
    out = {k: [0, 0] for k in KINDS}
    for foot in range(2):
        for wrong, other, kinds in ((f[:, foot] & ~t[:, foot], t[:, foot],
                                     ("late lift-off", "early landing", None, "false stance")),
                                    (t[:, foot] & ~f[:, foot], f[:, foot],
                                     ("early lift-off", "late landing", "stance split", "stance missed"))):
            for a, b in contact_stretches(wrong):
                before = a > 0 and other[a - 1]
                after = b < n and other[b]
                if before and after:
                    kind = kinds[2] or ("short truth gap bridged" if b - a <= short_gap else "lift or slide missed")
                elif before:
                    kind = kinds[0]
                elif after:
                    kind = kinds[1]
                else:
                    kind = kinds[3]
                out[kind][foot] += b - a
    return out


def gaps_closed(truth, short_gap: int = SHORT_GAP) -> np.ndarray:
    """The truth's contacts (N, 2) with their own gaps of <= short_gap frames closed."""
    out = np.asarray(truth, bool).copy()
    for foot in range(2):
        runs = contact_stretches(out[:, foot])
        for (_, b0), (a1, _) in zip(runs, runs[1:]):
            if a1 - b0 <= short_gap:
                out[b0:a1, foot] = True
    return out


def graph_inputs(clip: str, pair, work: Path, detections: Path | None, reuse: bool):
    """(times, ankles, heels, toes) contacts.csv's inputs of the graph's stages fed `detections`' run
    (cached in `work`)."""
    from bench.soles import sink_inputs
    from bench.truth import detections_of, replay_stages

    tag = f"{clip}_{pair[0]}_{pair[1]}_video"
    cache = work / f"{tag}_contact_inputs.npz"
    if reuse and cache.is_file():
        z = np.load(cache)
        return z["t"], z["a"], z["h"], z["s"]
    if detections is None:
        raise FileNotFoundError(f"--detections needed: no cached inputs at {cache}")
    logged = detections / f"{tag}.mcap"
    if not logged.is_file():
        raise FileNotFoundError(f"--detections: no run of {clip} {'+'.join(pair)} at {logged}")
    det = detections_of(logged, work / f"{tag}_detections.mcap")
    out, log, _ = replay_stages(RENDER / clip, pair, "video", det, work, [], name="calibration")
    t, a, h, s = sink_inputs(out, log)
    np.savez(cache, t=t, a=a, h=h, s=s)
    return t, a, h, s


def load_inputs(work: Path, detections: Path | None, reuse: bool) -> dict:
    """{(source, clip, pair): (times, ankles, heels, toes, truth contacts at those times)}."""
    out = {}
    for clip in CLIPS:
        times, pts = render_points(clip)
        truth = render_truth(times, pts)
        for pair in PAIRS:
            t, a, h, s = graph_inputs(clip, pair, work, detections, reuse)
            out["graph", clip, "+".join(pair)] = (t, a, h, s, truth[np.rint(t * FPS).astype(int)])
            p = mediapipe_points(clip, pair)
            out["direct", clip, "+".join(pair)] = (times, p["ankle"], p["heel"], p["toe"], truth)
    return out


def planted(inp, settings: ContactSettings) -> np.ndarray:
    t, a, h, s, _ = inp
    try:
        return foot_contacts(t, a, h, s, settings).planted
    except ContactError:
        return np.zeros((len(t), 2), bool)


def score(inp, settings: ContactSettings) -> dict:
    got, truth = planted(inp, settings), inp[4]
    return {"strict": contact_scores(got, truth), "tolerant": tolerant_scores(got, truth, 1),
            "kinds": error_kinds(got, truth), "truth_frames": int(truth.sum()), "found_frames": int(got.sum())}


def _grid(fit: bool):
    speeds = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8) if fit else (0.3, 0.45, 0.6, 0.8)
    windows = (0.133, 0.2, 0.267) if fit else (0.067, 0.133, 0.2, 0.267)
    for von, dv, w, hon, hoff in itertools.product(speeds, (0.0, 0.1, 0.2, 0.4), windows, (0.02, 0.03), (0.04, 0.06)):
        yield ContactSettings(von, hon, von + dv, hoff, 0.10, 0.10, w, fit)


def tune(inputs: dict, keys) -> tuple[float, ContactSettings, list]:
    """The fitted-speed grid's best mean F1 over `keys`; ties go to the lower speeds (the truth's)."""
    best = None
    for cs in _grid(True):
        f1 = [score(inputs[k], cs)["strict"]["f1"] for k in keys]
        if best is None or np.mean(f1) > best[0] + 1e-9:
            best = (float(np.mean(f1)), cs, f1)
    return best


def ceilings(inputs: dict) -> dict:
    """Per source and clip, the best mean F1 over its pairs of each grid (chord, fitted) chosen on that clip."""
    out = {}
    for source, clip in itertools.product(SOURCES, CLIPS):
        keys = [(source, clip, "+".join(p)) for p in PAIRS]
        for fit in (False, True):
            best = max(((float(np.mean([score(inputs[k], cs)["strict"]["f1"] for k in keys])), cs) for cs in _grid(fit)),
                       key=lambda x: x[0])
            out[f"{source}|{clip}|{'fitted' if fit else 'chord'}"] = {"f1": best[0], "settings": vars(best[1])}
    return out


def run(inputs: dict) -> list:
    rows = []
    for key, inp in inputs.items():
        row = {"source": key[0], "clip": key[1], "pair": key[2],
               "ceiling": contact_scores(gaps_closed(inp[4]), inp[4])["f1"]}
        for name, cs in RULES.items():
            row[name] = score(inp, cs)
        rows.append(row)
    return rows


def format_section(data: dict) -> str:
    rows, meta = data["rows"], data["meta"]
    tag = lambda c: " (tuning)" if c == TUNING_CLIP else " (held out)"  # noqa: E731
    lines = [f"## {SECTION}", "",
             f"`{meta['command']}` ({meta['date']}; {meta['machine']}; load {meta['load']}; {meta['seconds']:.0f} s). "
             "Inputs: MediaPipe's ankles, heels and foot indices of the renders, per pair. **graph**: contacts.csv's own "
             "inputs from graphs/video.yaml's stages fed the soles bench's logged detections (/work/notes/det/soles_det, "
             "`floor: calibration`, the true calibration; bench.soles.sink_inputs); **direct**: the precomputed "
             "landmarks (mediapipe/camK.npy) triangulated with the true cameras, the outlier and spline stages, no graph "
             "(bench.contacts.mediapipe_points). The truth: a heel or toe sole vertex within 5 cm of the floor and "
             "slower than 0.5 m/s over +-1 frame. The current rule (MEDIAPIPE_SETTINGS) was chosen on the graph's "
             "walk (bench/soles.py --tune); the fitted-speed candidate's thresholds on the graph's walk too (`--tune`); "
             "the dance and the direct inputs were not tuned on. 120 frames a clip, two feet: one frame is 0.4 % of "
             "the frames.", "",
             "### Per-frame F1: strict (the target, >= 0.95) and with a +-1 frame tolerance", "",
             "| input | clip | pair | current: P / R / **F1** | current, +-1 frame | fitted speed: P / R / **F1** | "
             "fitted speed, +-1 frame | ceiling: the truth with its <= 2-frame gaps closed |",
             "|---|---|---|---|---|---|---|---|"]

    def c(s):
        return f"{s['precision']:.3f} / {s['recall']:.3f} / **{s['f1']:.3f}**"

    for r in rows:
        lines.append(f"| {r['source']} | render/{r['clip']}{tag(r['clip'])} | {r['pair']} | {c(r['current']['strict'])} | "
                     f"{r['current']['tolerant']['f1']:.3f} | {c(r['fitted speed']['strict'])} | "
                     f"{r['fitted speed']['tolerant']['f1']:.3f} | {r['ceiling']:.3f} |")
    lines += ["", "### The current rule's wrong frames by kind, left + right foot", "",
              "| input | clip | pair | truth frames | " + " | ".join(KINDS) + " |",
              "|---|---|---|---:|" + "---:|" * len(KINDS)]
    for r in rows:
        k = r["current"]["kinds"]
        lines.append(f"| {r['source']} | render/{r['clip']} | {r['pair']} | {r['current']['truth_frames']} | "
                     + " | ".join(f"{k[x][0]}+{k[x][1]}" for x in KINDS) + " |")
    if data.get("ceilings"):
        lines += ["", "### The rule family's ceiling: the grid's best mean F1 over a clip's pairs, chosen on that clip "
                  "itself (a bound, not a setting)", "",
                  "| input | clip | chord (point_speed) | fitted speed (fitted_speed) |", "|---|---|---|---|"]
        ce = data["ceilings"]
        for s, cl in itertools.product(SOURCES, CLIPS):
            a, b = ce[f"{s}|{cl}|chord"], ce[f"{s}|{cl}|fitted"]
            fmt = lambda x: (f"**{x['f1']:.3f}** ({x['settings']['speed_on_m_s']:.2g}/{x['settings']['speed_off_m_s']:.2g} m/s, "  # noqa: E731
                             f"{x['settings']['speed_window_s']} s, {x['settings']['height_on_m'] * 1000:.0f}/"
                             f"{x['settings']['height_off_m'] * 1000:.0f} mm)")
            lines.append(f"| {s} | render/{cl} | {fmt(a)} | {fmt(b)} |")
    if data.get("tune"):
        t = data["tune"]
        lines += ["", f"`--tune` (the fitted-speed grid on the graph's walk pairs, ties to the lower speeds): "
                  f"mean F1 {t['f1']:.3f} ({', '.join(f'{x:.3f}' for x in t['f1s'])}) at {t['settings']}."]
    lines += ["", "What this says:", *SAYS]
    return "\n".join(lines) + "\n"


# Read from the tables above (the run of the date in the section), kept with them.
SAYS = [
    "- Where the errors are (the current rule, graph): on the tuning walk 25 and 26 wrong frames of 240 "
    "(cam1+cam2, cam3+cam4), all at a stance's ends: the left foot's contact runs 1-3 frames past the truth's "
    "toe-off (9 and 6 frames; MediaPipe's foot index sits on the ball of the foot, which stays down while the "
    "truth's toe vertex, low, rolls faster than 0.5 m/s), the truth's own 1-2 frame gaps inside a stance are "
    "bridged (10 and 8 frames: its heel or toe vertex moves faster than 0.5 m/s for a frame or two just after "
    "landing, the foot on the floor), landings a frame early or late (5 and 8), a lift-off a frame early (1 and 2), "
    "and in cam3+cam4 the truth's one-frame contact before such a gap (2). No whole stance is missed, no false "
    "stance. On the held-out dance 58 and 64 wrong frames, 50 and 40 of them one kind: the truth's 5-frame gaps "
    "while the dancer's foot swivels or slides on the floor (heel and toe vertices 28-59 mm up, moving 0.5-0.8 m/s) "
    "are not found: the foot stays planted through them. The direct triangulation (no graph) has the same kinds "
    "(34-42 and 49-76 frames), and more stances missed or split (its unsplined ankles).",
    "- The +-1 frame tolerance: the graph's walk reaches 0.980 and 0.968 (the target's 0.95): what is left on the "
    "walk is timing. With every other frame right, a rule that closes the truth's 1-2 frame gaps (every hysteresis "
    "does, and a detector's landmarks do not show a vertex's jump on impact) reaches at most 0.955 strict on the walk "
    "(the ceiling column): the strict 0.95 on the walk asks for every stance's both ends exact to the frame. The "
    "dance, +-1 frame, stays at 0.896-0.919: its errors are whole phases, not boundaries.",
    "- No thresholds on these tracks reach the target: the grid's best chosen on each clip by itself (the ceiling "
    "table, a bound not a setting) is 0.893-0.895 on the walk and 0.880-0.889 on the dance (graph), and the best "
    "settings differ (walk 0.8/0.9 m/s, dance 0.3/0.5 m/s): at the detector's points a walking stance (the ankle "
    "rolling over the foot, 2 cm of landmark scatter a frame) reads faster than the dancer's swivel (the points 45 mm "
    "in from the sole's ends, 1 cm scatter). Among the dance's found-planted frames the swivels are told apart by "
    "the heel's fitted speed (AUC 0.91-0.95, an ad-hoc check on these inputs) but at 0.3-0.4 m/s, where half the "
    "walk's true stance frames lie.",
    "- Tried, not adopted: the fitted speed (the slope through every seen sample of 0.267 s, fitted_speed, with "
    "the truth's 0.5 m/s; `--tune` on the graph's walk) moves the graph's figures by -0.006 to +0.020 (dance "
    "0.856 -> 0.872, 0.838 -> 0.858) but loses 0.026 and 0.087 on the direct walk; and, in ad-hoc scripts on these "
    "inputs (not in this bench): a veto on the foot's turn rate (heel-to-toe direction, above 0.5 m/s over half a "
    "foot: 3.6 rad/s), on the heel's rise above the toe or the ankle's above its level at a stance's tail, on the "
    "ankle's speed, and thresholds scaled by the take's own planted speed or by each track's scatter: none moved "
    "the walk's mean F1 by more than +0.01 without losing the dance, or the reverse. MEDIAPIPE_SETTINGS stays.",
]



def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, default=None, help="the replays and their cached inputs")
    ap.add_argument("--detections", type=Path, default=None,
                    help="the soles bench's whole runs (`{clip}_{cam}_{cam}_video.mcap`): their detections replayed")
    ap.add_argument("--reuse", action="store_true", help="reuse the cached inputs in --work")
    ap.add_argument("--tune", action="store_true", help="the fitted-speed candidate's grid on the graph's walk")
    ap.add_argument("--ceiling", action="store_true", help="each clip's own best of the grids (slow)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--from-json", type=Path, default=None)
    ap.add_argument("--write", action="store_true")
    a = ap.parse_args(argv)
    if a.from_json:
        data = json.loads(a.from_json.read_text())
    else:
        start = time.monotonic()
        work = a.work or Path(tempfile.mkdtemp(prefix="contact_errors_"))
        work.mkdir(parents=True, exist_ok=True)
        inputs = load_inputs(work, a.detections, a.reuse)
        data = {"rows": run(inputs)}
        if a.tune:
            f1, cs, f1s = tune(inputs, [("graph", TUNING_CLIP, "+".join(p)) for p in PAIRS])
            data["tune"] = {"f1": f1, "f1s": f1s, "settings": vars(cs)}
        if a.ceiling:
            data["ceilings"] = ceilings(inputs)
        data["meta"] = {"date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
                        "machine": results.machine(), "load": " ".join(f"{x:.1f}" for x in os.getloadavg()),
                        "seconds": time.monotonic() - start,
                        "command": "python bench/contact_errors.py " + " ".join(argv if argv is not None else sys.argv[1:])}
        if a.json:
            a.json.write_text(json.dumps(data, indent=1))
    results.print_and_write(SECTION, format_section(data), a.write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
