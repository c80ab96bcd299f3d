"""The run's summary as a short self-contained HTML page and as text for the terminal.

The summary is a plain dict (every field optional; unknown fields are listed under "Other"):

    {
      "title": "walk 07_03",
      "frames_in": 416, "frames_out": 398,          # frames entering the pipeline / in the animation
      "scale": 0.973,                               # character head height / actor head height
      "stages": {                                   # what each stage rejected, in pipeline order
          "outliers": 14,                           # a count, or
          "limb lengths": {"rejected": 4, "of": 402, "unit": "frames", "note": "..."},
      },
      "missing_by_effector": {                      # per effector: frames by why it is not in the motion
          "Head": {"frames": 100, "ok": 90, "left: low confidence": 6, "outlier": 4}, ...
      },
      "cameras": [                                  # per camera (renderer: triangulate's views)
          {"camera": "cam1", "frames": 120, "person": 120, "seen": {"Head": 118, ...},
           "set_aside": {"Head": 2, ...}, "reprojection_px": [3.1, 9.8]}, ...   # median, p95
      ],
      "accuracy": {                                 # when a ground truth is known
          "effector_rmse_mm": 11.2,                 # a number, or per effector / joint:
          "joint_rmse_deg": {"L_Elbow_Angle": 3.1, ...},
      },
    }

The page has inline CSS; the PNGs are linked by their paths relative to the page (or embedded as
data URIs with ``embed_images=True``, for a single file to mail around). Given the take (``take``:
viz.take_view), the page opens with it in 3D, played by the page's own script (nothing fetched).
"""
from __future__ import annotations

import base64
import html
import math
import numbers
from pathlib import Path, PurePosixPath
from typing import Any, Mapping

KNOWN_FIELDS = ("title", "frames_in", "frames_out", "scale", "stages", "missing_by_effector", "accuracy",
                "missing_by_joint", "missing_by_keypoint", "faults", "cameras")
# The full body's per-joint and per-point tables (csv_sink's summary), as the effectors' one.
_PER_NAME_TABLES = (("missing_by_joint", "Frames per joint of the full body, by what the BVH does there: solved "
                                         "from its points, filled by the spline (a point missing or an angle "
                                         "outside the joint limits, bridged), held (the nearest solved pose), "
                                         "at rest (never solved)"),
                    ("missing_by_keypoint", "Frames per whole-body point: kept, missing and rejected (outlier, length)"))
ACCURACY_FIELDS = {"effector_rmse_mm": ("End-effector RMSE", "mm", 1), "joint_rmse_deg": ("Joint RMSE", "deg", 2)}

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.4em; } h2 { font-size: 1.1em; margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.4em 0; }
th, td { border-bottom: 1px solid #ddd; padding: 0.25em 0.9em; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
img { max-width: 100%; border: 1px solid #ccc; margin: 0.5em 0; }
.note { color: #666; font-size: 0.9em; }
"""


class ReportInputError(ValueError):
    """A summary field of the wrong type (names the field)."""


def _plain(value: Any) -> Any:
    """numpy scalars -> Python scalars (without importing numpy)."""
    item = getattr(value, "item", None)
    if callable(item) and getattr(value, "shape", None) == ():
        return item()
    return value


def _count(value: Any, where: str) -> int:
    value = _plain(value)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
        raise ReportInputError(f"summary[{where}] must be a non-negative integer, got {value!r}")
    return int(value)


def _number(value: Any, where: str) -> float:
    value = _plain(value)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ReportInputError(f"summary[{where}] must be a number, got {value!r}")
    return float(value)


def _stages(stages: Any) -> list[dict]:
    if not isinstance(stages, Mapping):
        raise ReportInputError(f"summary['stages'] must be a mapping of stage name -> count, got {type(stages).__name__}")
    rows = []
    for name, value in stages.items():
        where = f"'stages'][{name!r}"
        if isinstance(value, Mapping):
            unknown = sorted(set(value) - {"rejected", "of", "unit", "note"})
            if unknown or "rejected" not in value:
                raise ReportInputError(f"summary[{where}] needs 'rejected' and may have 'of', 'unit', 'note'; "
                                       f"got keys {sorted(value)}")
            rows.append({"name": str(name), "rejected": _count(value["rejected"], where + "]['rejected'"),
                         "of": None if value.get("of") is None else _count(value["of"], where + "]['of'"),
                         "unit": str(value.get("unit", "")), "note": str(value.get("note", ""))})
        else:
            rows.append({"name": str(name), "rejected": _count(value, where), "of": None, "unit": "", "note": ""})
    return rows


def _accuracy(accuracy: Any) -> list[dict]:
    if not isinstance(accuracy, Mapping):
        raise ReportInputError(f"summary['accuracy'] must be a mapping, got {type(accuracy).__name__}")
    sections = []
    for key, value in accuracy.items():
        label, unit, digits = ACCURACY_FIELDS.get(key, (str(key), "", 3))
        where = f"'accuracy'][{key!r}"
        if isinstance(value, Mapping):
            items = [(str(k), _number(v, f"{where}][{k!r}")) for k, v in value.items()]
        else:
            items = [("all", _number(value, where))]
        sections.append({"label": label, "unit": unit, "digits": digits, "items": items})
    return sections


def _missing(value: Any, key: str = "missing_by_effector") -> tuple[list[str], list[tuple[str, list[int]]]]:
    """missing_by_effector (or `key`) -> (effector names, [(reason, count per effector)]), reasons in first-seen order."""
    if not isinstance(value, Mapping):
        raise ReportInputError(f"summary[{key!r}] must be a mapping, got {type(value).__name__}")
    names = [str(k) for k in value]
    counts: list[dict] = []            # per effector {reason: frames}, each value checked once
    reasons: list[str] = []
    for e, per in value.items():
        if not isinstance(per, Mapping):
            raise ReportInputError(f"summary[{key!r}][{e!r}] must be a mapping of reason -> frames")
        counts.append({str(r): _count(n, f"{key!r}][{e!r}][{r!r}") for r, n in per.items()})
        reasons += [r for r in counts[-1] if r not in reasons]
    return names, [(r, [c.get(r, 0) for c in counts]) for r in reasons]


def _cameras(value: Any) -> list[tuple]:
    """The per-camera rows: (camera, frames, frames with the person, each effector's frames seen
    (set aside), reprojection median / p95 px); the effectors' names as the first row's."""
    if not isinstance(value, list) or not all(isinstance(r, Mapping) and "camera" in r for r in value):
        raise ReportInputError(f"'cameras' must be a list of per-camera mappings with 'camera', got {value!r}")
    rows = []
    for r in value:
        seen, aside = dict(r.get("seen") or {}), dict(r.get("set_aside") or {})
        per = [f"{_count(n, 'cameras seen ' + e)}" + (f" ({aside[e]})" if aside.get(e) else "") for e, n in seen.items()]
        rep = r.get("reprojection_px")
        rows.append((str(r["camera"]), _count(r.get("frames", 0), "cameras frames"),
                     _count(r.get("person", 0), "cameras person"), list(seen), per,
                     "-" if not rep else f"{_number(rep[0], 'reprojection'):.1f} / {_number(rep[1], 'reprojection'):.1f}"))
    return rows


def _flatten(prefix: str, value: Any, out: list) -> None:
    if isinstance(value, Mapping):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}", v, out)
    elif isinstance(value, (list, tuple)):
        out.append((prefix, ", ".join(str(_plain(v)) for v in value)))
    else:
        out.append((prefix, _plain(value)))


def _normalise(summary: Mapping) -> dict:
    if not isinstance(summary, Mapping):
        raise ReportInputError(f"summary must be a mapping, got {type(summary).__name__}")
    out: dict = {"title": str(summary.get("title", "Motion capture run"))}
    out["frames_in"] = None if summary.get("frames_in") is None else _count(summary["frames_in"], "'frames_in'")
    out["frames_out"] = None if summary.get("frames_out") is None else _count(summary["frames_out"], "'frames_out'")
    out["scale"] = None if summary.get("scale") is None else _number(summary["scale"], "'scale'")
    out["stages"] = _stages(summary["stages"]) if summary.get("stages") is not None else []
    out["accuracy"] = _accuracy(summary["accuracy"]) if summary.get("accuracy") is not None else []
    out["missing"] = _missing(summary["missing_by_effector"]) if summary.get("missing_by_effector") else None
    out["faults"] = [str(f) for f in summary.get("faults") or []]     # a degraded take: what, where, which frames
    out["per_name"] = [(title, _missing(summary[key], key)) for key, title in _PER_NAME_TABLES if summary.get(key)]
    out["cameras"] = _cameras(summary.get("cameras") or [])
    other: list = []
    for key, value in summary.items():
        if key not in KNOWN_FIELDS:
            _flatten(str(key), value, other)
    out["other"] = other
    return out


def _fmt(value: float | None, digits: int) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value:.{digits}f}"


def _fmt_other(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _rejected_text(row: dict) -> str:
    text = f"{row['rejected']}"
    if row["of"] is not None:
        pct = 100.0 * row["rejected"] / row["of"] if row["of"] else 0.0
        text += f" of {row['of']} ({pct:.1f}%)"
    if row["unit"]:
        text += f" {row['unit']}"
    return text


def format_summary_text(summary: Mapping) -> str:
    """The summary as aligned plain text for the terminal."""
    s = _normalise(summary)
    lines = [s["title"], "=" * len(s["title"])]
    if s["frames_in"] is not None or s["frames_out"] is not None:
        lines.append(f"frames in / out : {s['frames_in'] if s['frames_in'] is not None else 'n/a'} / "
                     f"{s['frames_out'] if s['frames_out'] is not None else 'n/a'}")
    if s["scale"] is not None:
        lines.append(f"scale           : {s['scale']:.4f}")
    if s["faults"]:
        lines.append("faults (a degraded take):")
        lines += [f"  {f}" for f in s["faults"]]
    if s["stages"]:
        lines.append("rejected per stage:")
        width = max(len(r["name"]) for r in s["stages"])
        for r in s["stages"]:
            note = f"  ({r['note']})" if r["note"] else ""
            lines.append(f"  {r['name']:<{width}} : {_rejected_text(r)}{note}")
    if s["missing"] is not None:
        names, rows = s["missing"]
        width = max(len(r) for r, _ in rows)
        lines.append("frames per effector (missing: why):")
        lines.append(f"  {'':<{width}}   " + " ".join(f"{n:>9}" for n in names))
        lines += [f"  {r:<{width}} : " + " ".join(f"{c:>9}" for c in counts) for r, counts in rows]
    for title, (names, rows) in s["per_name"]:      # one row per joint (point), its counts across
        width = max(len(n) for n in names)
        reasons = [r for r, _ in rows]
        lines.append(title + ":")
        cols = [max(11, len(r)) for r in reasons]          # a long word widens its column
        lines.append(f"  {'':<{width}}   " + " ".join(f"{r:>{w}}" for r, w in zip(reasons, cols)))
        lines += [f"  {n:<{width}} : " + " ".join(f"{counts[i]:>{w}}" for (_, counts), w in zip(rows, cols))
                  for i, n in enumerate(names)]
    if s["cameras"]:
        lines.append("cameras (frames, with the person, reprojection px median / p95):")
        width = max(len(r[0]) for r in s["cameras"])
        lines += [f"  {r[0]:<{width}} : {r[1]} frames, {r[2]} with the person, {r[5]} px" for r in s["cameras"]]
    for sec in s["accuracy"]:
        unit = f" ({sec['unit']})" if sec["unit"] else ""
        if len(sec["items"]) == 1 and sec["items"][0][0] == "all":
            lines.append(f"{sec['label']}{unit}: {_fmt(sec['items'][0][1], sec['digits'])}")
        else:
            lines.append(f"{sec['label']}{unit}:")
            width = max(len(k) for k, _ in sec["items"])
            lines += [f"  {k:<{width}} : {_fmt(v, sec['digits'])}" for k, v in sec["items"]]
    if s["other"]:
        lines.append("other:")
        width = max(len(k) for k, _ in s["other"])
        lines += [f"  {k:<{width}} : {_fmt_other(v)}" for k, v in s["other"]]
    return "\n".join(lines) + "\n"


def _table(rows: list[tuple], header: tuple | None = None, numeric_cols: tuple = ()) -> str:
    out = ["<table>"]
    if header:
        out.append("<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>")
    for row in rows:
        cells = []
        for i, cell in enumerate(row):
            cls = ' class="num"' if i in numeric_cols else ""
            cells.append(f"<td{cls}>{html.escape(str(cell))}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _image_src(page_dir: Path, rel: str, embed: bool) -> str:
    if not isinstance(rel, str) or not rel:
        raise ReportInputError(f"images: expected a relative PNG path, got {rel!r}")
    if PurePosixPath(rel).is_absolute() or Path(rel).is_absolute():
        raise ReportInputError(f"images: {rel!r} must be relative to the report's folder {page_dir}")
    file = page_dir / rel
    if not file.is_file():
        raise ReportInputError(f"images: {rel!r} not found at {file}")
    if not embed:
        return html.escape(PurePosixPath(*Path(rel).parts).as_posix(), quote=True)
    data = file.read_bytes()
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        raise ReportInputError(f"images: {file} is not a PNG file")
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def write_report(path, summary: Mapping, images: list[str] = (), embed_images: bool = False,
                 take: Mapping | None = None) -> Path:
    """Write the HTML report to ``path``; ``images`` are PNG paths relative to the page's folder;
    ``take`` (viz.take_view.take_data's dict): the take itself, played in 3D at the top of the page."""
    path = Path(path)
    if path.suffix.lower() not in (".html", ".htm"):
        raise ReportInputError(f"{path}: the report must be an .html file")
    s = _normalise(summary)
    page_dir = path.parent
    srcs = [(rel, _image_src(page_dir, rel, embed_images)) for rel in images]

    body = [f"<h1>{html.escape(s['title'])}</h1>"]
    if take is not None:
        from .take_view import take_section

        body.append(take_section(take))
    overview = []
    if s["frames_in"] is not None:
        overview.append(("Frames in", s["frames_in"]))
    if s["frames_out"] is not None:
        overview.append(("Frames out", s["frames_out"]))
    if s["scale"] is not None:
        overview.append(("Scale (character / actor head height)", f"{s['scale']:.4f}"))
    if overview:
        body += ["<h2>Overview</h2>", _table(overview, numeric_cols=(1,))]
    if s["faults"]:
        body += ["<h2>Faults: a degraded take</h2>", "<ul>"] + [f"<li>{html.escape(f)}</li>" for f in s["faults"]] + ["</ul>"]
    if s["stages"]:
        rows = [(r["name"], _rejected_text(r), r["note"]) for r in s["stages"]]
        body += ["<h2>Rejected per stage</h2>", _table(rows, ("stage", "rejected", "note"), numeric_cols=(1,))]
    if s["missing"] is not None:
        names, rows = s["missing"]
        body += ["<h2>Frames per effector: kept, and why missing or rejected</h2>",
                 _table([(r, *counts) for r, counts in rows], ("", *names), numeric_cols=tuple(range(1, len(names) + 1))),
                 '<p class="note">"left: …" / "right: …": not detected in that camera (no person, low confidence, '
                 'outside the image, another person); "off epipolar line" / "reprojection error": seen in both '
                 'but not triangulated; "no partner frame": one camera\'s frame only; outlier, length, '
                 'joint_limit: rejected by those stages (flags.csv\'s words); held: kept, but a joint above it '
                 'was not solved (the BVH holds a pose there, effectors.csv is empty).</p>']
    if s["cameras"]:
        effectors = s["cameras"][0][3]
        body += ["<h2>Cameras: what each saw</h2>",
                 _table([(r[0], r[1], r[2], *r[4], r[5]) for r in s["cameras"]],
                        ("camera", "frames", "with the person", *(f"{e} seen" for e in effectors),
                         "reprojection px (median / p95)"), numeric_cols=tuple(range(1, len(effectors) + 4))),
                 '<p class="note">Per camera: the frames it gave, those it found the person in, each effector\'s '
                 'frames seen (in brackets: set aside, its view disagreeing with the others\'), and the '
                 'triangulated effectors\' reprojection error in its image over the views used.</p>']
    for title, (names, rows) in s["per_name"]:
        reasons = [r for r, _ in rows]
        body += [f"<h2>{html.escape(title)}</h2>",
                 _table([(n, *(counts[i] for _, counts in rows)) for i, n in enumerate(names)], ("", *reasons),
                        numeric_cols=tuple(range(1, len(reasons) + 1)))]
    if s["accuracy"]:
        body.append("<h2>Accuracy against the ground truth</h2>")
        for sec in s["accuracy"]:
            unit = f" ({sec['unit']})" if sec["unit"] else ""
            rows = [(k, _fmt(v, sec["digits"])) for k, v in sec["items"]]
            body += [f"<p>{html.escape(sec['label'] + unit)}</p>", _table(rows, numeric_cols=(1,))]
    if s["other"]:
        body += ["<h2>Other</h2>", _table([(k, _fmt_other(v)) for k, v in s["other"]], numeric_cols=(1,))]
    if srcs:
        body.append("<h2>Plots</h2>")
        body += [f'<figure><img src="{src}" alt="{html.escape(rel, quote=True)}">'
                 f'<figcaption class="note">{html.escape(rel)}</figcaption></figure>' for rel, src in srcs]
    page = ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(s['title'])}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
            + "\n".join(body) + "\n</body>\n</html>\n")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page, encoding="utf-8")
    return path
