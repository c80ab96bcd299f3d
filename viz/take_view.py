"""The take itself in report.html: the character in 3D and each point's flags along a timeline.

`take_data` packs a run's take (times, the skeleton's joint positions per frame, its parents, each
foot's contacts, each point's word per frame: flags.csv's words) into a plain dict; `take_section`
gives the page's HTML for it: a JSON block, two canvases and the page's own script (no library,
nothing fetched) that draws the skeleton in perspective on a floor grid, plays and scrubs it (a
slider, play/pause, the arrow keys and space), turns it with the mouse (drag; the wheel zooms), and
draws under it a timeline: a row per foot (planted) and per point (its word), a cursor at the frame
shown; clicking or dragging on the timeline seeks. The page opens at the frame in its address's
`#frame=N` (0 without), so a link (and a test's screenshot) can show a chosen frame.
"""
from __future__ import annotations

import json

import numpy as np

# Each word's colour on the timeline and on the point's dot (flags.csv's words; "planted" for contacts).
WORD_COLOURS = {"ok": "#3a9d3a", "clamped": "#8fd18f", "missing": "#9a9a9a", "outlier": "#f0a020",
                "length": "#a050c8", "joint_limit": "#e03030", "held": "#30c0d0", "unreachable": "#d0d040",
                "planted": "#1f4e9a", "not planted": "#dde6ee", "unknown": "#f4f4f4"}


class TakeDataError(ValueError):
    """A take given to the report in the wrong shape (names the field)."""


def take_data(times, positions, joint_names, parents, contacts=None, point_words=None) -> dict:
    """The take as the page's script reads it.

    times (N,) s; positions (N, J, 3) m, world, +Y up (NaN: not drawn); parents (J,) index or -1;
    contacts (N, 2) left/right foot 1 planted, 0 not, NaN unknown (or None); point_words
    {point: (N,) words} (or None), in the order given."""
    t = np.asarray(times, np.float64)
    pos = np.asarray(positions, np.float64)
    n = len(t)
    if t.ndim != 1 or n < 1:
        raise TakeDataError(f"take: times must be (N >= 1,), got {t.shape}")
    if pos.shape != (n, len(joint_names), 3):
        raise TakeDataError(f"take: positions must be ({n}, {len(joint_names)}, 3), got {pos.shape}")
    if len(parents) != len(joint_names) or any(not -1 <= int(p) < len(joint_names) for p in parents):
        raise TakeDataError(f"take: parents must be {len(joint_names)} indices (-1: the root), got {list(parents)}")
    mm = np.where(np.isfinite(pos), np.round(pos * 1000.0), np.nan)
    words = [w for w in WORD_COLOURS]
    rows = []
    if contacts is not None:
        c = np.asarray(contacts, np.float64)
        if c.shape != (n, 2):
            raise TakeDataError(f"take: contacts must be ({n}, 2), got {c.shape}")
        for k, side in enumerate(("Left", "Right")):
            code = np.where(np.isnan(c[:, k]), words.index("unknown"),
                            np.where(c[:, k] > 0, words.index("planted"), words.index("not planted")))
            rows.append({"name": f"{side}Foot planted", "codes": code.astype(int).tolist()})
    for name, w in (point_words or {}).items():
        w = [str(x) for x in w]
        if len(w) != n:
            raise TakeDataError(f"take: point {name!r} has {len(w)} words for {n} frames")
        for x in w:
            if x not in words:
                words.append(x)
        rows.append({"name": str(name), "codes": [words.index(x) for x in w]})
    dt = np.diff(t)
    fps = float(1.0 / np.median(dt)) if n > 1 and np.median(dt) > 0 else 30.0
    from .video import SIDE_COLOURS                 # the video's colours for the sides

    sides = {k: "#%02x%02x%02x" % (r, g, b) for k, (b, g, r) in SIDE_COLOURS.items()}
    return {"fps": fps, "sides": sides, "t": [round(float(x), 4) for x in t], "names": [str(j) for j in joint_names],
            "parents": [int(p) for p in parents],
            "pos": [[None if np.isnan(v) else int(v) for v in row] for row in mm.reshape(n, -1)],
            "words": words, "colours": [WORD_COLOURS.get(w, "#000000") for w in words], "rows": rows}


_SCRIPT = r"""
(function () {
  const take = JSON.parse(document.getElementById('take-data').textContent);
  const n = take.t.length, J = take.names.length;
  const view = document.getElementById('take-view'), tl = document.getElementById('take-timeline');
  const slider = document.getElementById('take-slider'), label = document.getElementById('take-frame');
  const button = document.getElementById('take-play');
  const vc = view.getContext('2d'), tc = tl.getContext('2d');
  slider.max = String(n - 1);
  let frame = 0, yaw = 0.6, pitch = 0.25, zoom = 1.0, playing = false, last = null, clock = 0;
  const side = (name) => take.sides[name.startsWith('Left') ? 'left' : (name.startsWith('Right') ? 'right' : 'centre')];
  const dotOf = {};                       // joint index -> timeline row (the point's word on its dot)
  take.rows.forEach((r, k) => { const j = take.names.indexOf(r.name); if (j >= 0) dotOf[j] = k; });
  function point(f, j) {
    const p = take.pos[f];
    const x = p[3 * j], y = p[3 * j + 1], z = p[3 * j + 2];
    return (x === null || y === null || z === null) ? null : [x / 1000, y / 1000, z / 1000];
  }
  function target(f) {                    // the camera follows the root along the floor
    const r = point(f, 0);
    return r ? [r[0], 0.9, r[2]] : [0, 0.9, 0];
  }
  function project(p, c) {
    const dx = p[0] - c[0], dy = p[1] - c[1], dz = p[2] - c[2];
    const cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    const x = cy * dx - sy * dz, z1 = sy * dx + cy * dz;
    const y = cp * dy - sp * z1, z = sp * dy + cp * z1;
    const dist = 3.2 / zoom, depth = dist - z;
    if (depth < 0.1) return null;
    const f = view.height * 1.1;
    return [view.width / 2 + f * x / depth, view.height / 2 - f * y / depth];
  }
  function line(a, b, colour, width) {
    if (!a || !b) return;
    vc.strokeStyle = colour; vc.lineWidth = width;
    vc.beginPath(); vc.moveTo(a[0], a[1]); vc.lineTo(b[0], b[1]); vc.stroke();
  }
  function drawView() {
    const c = target(frame);
    vc.fillStyle = '#1e2228'; vc.fillRect(0, 0, view.width, view.height);
    const gx = Math.round(c[0] * 2) / 2, gz = Math.round(c[2] * 2) / 2;
    for (let k = -6; k <= 6; k++) {       // the floor (Y = 0), a line every 0.5 m
      line(project([gx + k / 2, 0, gz - 3], c), project([gx + k / 2, 0, gz + 3], c), '#3a4048', 1);
      line(project([gx - 3, 0, gz + k / 2], c), project([gx + 3, 0, gz + k / 2], c), '#3a4048', 1);
    }
    for (let j = 0; j < J; j++) {         // bones
      const p = take.parents[j];
      if (p >= 0) line(project(point(frame, p), c), project(point(frame, j), c), side(take.names[j]), 4);
    }
    for (let j = 0; j < J; j++) {         // joints; a point's dot in its word's colour
      const q = point(frame, j), s = q && project(q, c);
      if (!s) continue;
      const row = dotOf[j];
      vc.fillStyle = row === undefined ? '#ffffff' : take.colours[take.rows[row].codes[frame]];
      vc.beginPath(); vc.arc(s[0], s[1], row === undefined ? 3 : 6, 0, 2 * Math.PI); vc.fill();
    }
    take.rows.forEach((r) => {           // a planted foot: a ring on the floor under it
      if (!r.name.endsWith(' planted') || take.words[r.codes[frame]] !== 'planted') return;
      const q = point(frame, take.names.indexOf(r.name.split(' ')[0]));
      const s = q && project([q[0], 0, q[2]], c);
      if (!s) return;
      vc.strokeStyle = take.colours[r.codes[frame]]; vc.lineWidth = 3;
      vc.beginPath(); vc.ellipse(s[0], s[1], 14, 6, 0, 0, 2 * Math.PI); vc.stroke();
    });
    vc.fillStyle = '#e8e8e8'; vc.font = '14px sans-serif';
    vc.fillText('frame ' + frame + ' of ' + n + ', ' + take.t[frame].toFixed(3) + ' s', 10, 20);
    vc.fillStyle = take.sides.left; vc.fillText('left', 10, view.height - 10);
    vc.fillStyle = take.sides.right; vc.fillText('right', 44, view.height - 10);
  }
  const LEFT = 150, ROW = 14;
  function drawTimeline() {
    tl.height = Math.max(40, take.rows.length * ROW + 24);
    tc.fillStyle = '#ffffff'; tc.fillRect(0, 0, tl.width, tl.height);
    const w = (tl.width - LEFT) / n;
    tc.font = '11px sans-serif';
    take.rows.forEach((r, k) => {
      tc.fillStyle = '#333'; tc.fillText(r.name, 4, k * ROW + 11);
      for (let f = 0; f < n; f++) {
        tc.fillStyle = take.colours[r.codes[f]];
        tc.fillRect(LEFT + f * w, k * ROW + 1, Math.ceil(w), ROW - 2);
      }
    });
    let x = 4; const y = take.rows.length * ROW + 16;   // the legend: the words this take uses
    const used = new Set(); take.rows.forEach((r) => r.codes.forEach((c) => used.add(c)));
    take.words.forEach((word, k) => {
      if (!used.has(k)) return;
      tc.fillStyle = take.colours[k]; tc.fillRect(x, y - 9, 10, 10);
      tc.fillStyle = '#333'; tc.fillText(word, x + 13, y); x += 20 + tc.measureText(word).width;
    });
    tc.fillStyle = '#000'; tc.fillRect(LEFT + (frame + 0.5) * w - 1, 0, 2, take.rows.length * ROW);
  }
  function show(f) {
    frame = Math.max(0, Math.min(n - 1, Math.round(f)));
    slider.value = String(frame); label.textContent = frame + ' / ' + (n - 1);
    drawView(); drawTimeline();
  }
  function tick(now) {
    if (!playing) return;
    if (last !== null) clock += (now - last) / 1000;
    last = now;
    let f = frame;
    while (f < n - 1 && take.t[f + 1] - take.t[0] <= clock) f++;
    if (f >= n - 1) { clock = 0; f = 0; }
    show(f); requestAnimationFrame(tick);
  }
  function play(on) {
    playing = on; button.textContent = on ? 'Pause' : 'Play'; last = null;
    clock = take.t[frame] - take.t[0];
    if (on) requestAnimationFrame(tick);
  }
  button.addEventListener('click', () => play(!playing));
  slider.addEventListener('input', () => { play(false); show(Number(slider.value)); });
  let drag = null;
  view.addEventListener('mousedown', (e) => { drag = [e.clientX, e.clientY, yaw, pitch]; });
  window.addEventListener('mouseup', () => { drag = null; });
  window.addEventListener('mousemove', (e) => {
    if (!drag) return;
    yaw = drag[2] + (e.clientX - drag[0]) * 0.01;
    pitch = Math.max(-1.4, Math.min(1.4, drag[3] + (e.clientY - drag[1]) * 0.01));
    drawView();
  });
  view.addEventListener('wheel', (e) => {
    e.preventDefault(); zoom = Math.max(0.3, Math.min(5, zoom * Math.exp(-e.deltaY * 0.001))); drawView();
  }, {passive: false});
  function seek(e) {
    const r = tl.getBoundingClientRect(), x = (e.clientX - r.left) * tl.width / r.width;
    if (x >= LEFT) { play(false); show((x - LEFT) / ((tl.width - LEFT) / n) - 0.5); }
  }
  let scrub = false;
  tl.addEventListener('mousedown', (e) => { scrub = true; seek(e); });
  tl.addEventListener('mousemove', (e) => { if (scrub) seek(e); });
  window.addEventListener('mouseup', () => { scrub = false; });
  document.addEventListener('keydown', (e) => {
    if (e.key === 'ArrowRight') { play(false); show(frame + 1); }
    else if (e.key === 'ArrowLeft') { play(false); show(frame - 1); }
    else if (e.key === ' ' && e.target === document.body) { e.preventDefault(); play(!playing); }
  });
  function fromAddress() {
    const m = /frame=(\d+)/.exec(window.location.hash);
    show(m ? Number(m[1]) : frame);
  }
  window.addEventListener('hashchange', fromAddress);
  fromAddress();
})();
"""


def take_section(take: dict) -> str:
    """The page's HTML for `take` (take_data's dict): the 3D view, the controls, the timeline, the script."""
    data = json.dumps(take, separators=(",", ":")).replace("</", "<\\/")     # safe inside <script>
    n = len(take["t"])
    return "\n".join([
        "<h2>The take</h2>",
        '<p class="note">Drag to turn, the wheel to zoom; the slider, the arrow keys or a click on the '
        'timeline to move; the dots of the end-effectors and the timeline\'s rows are coloured by '
        'flags.csv\'s words, the feet\'s rows by contacts.csv.</p>',
        '<canvas id="take-view" width="720" height="480" style="cursor: grab; display: block;"></canvas>',
        f'<div><button id="take-play" type="button">Play</button> '
        f'<input id="take-slider" type="range" min="0" max="{n - 1}" value="0" style="width: 560px;"> '
        '<span id="take-frame"></span></div>',
        '<canvas id="take-timeline" width="1100" height="60" style="display: block;"></canvas>',
        f'<script type="application/json" id="take-data">{data}</script>',
        f"<script>{_SCRIPT}</script>",
    ])
