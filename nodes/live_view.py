"""live_view: the character beside the camera images as the take runs, a page on a local web server.

Takes limit_filter's BodyPoseFrames (`body`) and, optionally, the capture's preview pairs
(`frames`, StereoFrame); for each pose it draws the full body (motion.body.full.full_body_fk,
viz.video.render_body_frame: the camera follows the root) between the left and right images of the
pair grabbed nearest the pose's stamp, and keeps the newest picture as a JPEG. A web server
(the standard library's, a thread) on `host`:`port` (loopback unless a graph says otherwise; port 0,
or a port already taken: any free one) serves
- `/`: the page (no external script: a few inline lines fetch the next picture when the last has loaded);
- `/frame.jpg`: the newest picture (a grey "waiting for the first pose" before one);
- `/status.json`: {"poses": drawn so far, "stamp": the newest pose's, "url"}.
The URL goes to the log when the server is up. Drawing costs a few ms a pose: at most `max_fps`
pictures a second are drawn (the others skipped, counted), so a slow machine keeps up.
"""
from __future__ import annotations

import json
import threading
import time
from collections import deque
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np

from bus.node import Input, Node, main
from bus.params import Param
from msgs import StereoFrame
from msgs.types import BodyPoseFrame

from .common import full_body_of

PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>{title}</title>
<style>body{{background:#202020;color:#ddd;font:14px sans-serif;margin:12px}} img{{max-width:100%}}</style>
</head><body>
<div id="s">{title}: waiting for the first pose</div>
<img id="v" src="/frame.jpg" alt="the live pose beside the cameras">
<script>
// the next picture once the last has loaded; again after a pause where the server is gone
var n = 0, img = document.getElementById("v"), s = document.getElementById("s");
function next() {{ img.src = "/frame.jpg?n=" + (++n); }}
img.onload = function () {{ setTimeout(next, {poll_ms}); }};
img.onerror = function () {{ setTimeout(next, 500); }};
setInterval(function () {{
  fetch("/status.json").then(function (r) {{ return r.json(); }}).then(function (j) {{
    s.textContent = "{title}: " + j.poses + " poses drawn" + (j.stamp === null ? "" : ", t = " + j.stamp.toFixed(2) + " s");
  }}).catch(function () {{}});
}}, 1000);
</script></body></html>
"""


def _jpeg(img: np.ndarray, quality: int) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", img, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise ValueError(f"cannot JPEG-encode a {img.shape} picture")
    return buf.tobytes()


def _to_height(img: np.ndarray, h: int) -> np.ndarray:
    import cv2

    if img.shape[0] == h:
        return img
    return cv2.resize(img, (max(1, round(img.shape[1] * h / img.shape[0])), h), interpolation=cv2.INTER_AREA)


def compose(body_image: np.ndarray, left=None, right=None) -> np.ndarray:
    """The left image, the character, the right image side by side at the character's height (BGR)."""
    h = body_image.shape[0]
    parts = [_to_height(np.asarray(left), h)] if left is not None else []
    parts.append(body_image)
    if right is not None:
        parts.append(_to_height(np.asarray(right), h))
    return np.hstack(parts)


class LiveView(Node):
    """Serves the newest pose, drawn beside the camera images, as a local web page."""

    type_name = "live_view"
    inputs = {"body": BodyPoseFrame, "frames": Input(StereoFrame, required=False)}
    outputs = {}
    params = {
        "host": Param(str, "127.0.0.1", "the address the page is served on (loopback: this machine only)"),
        "port": Param(int, 8090, "the page's port; 0 = any free one (the log says which)"),
        "height": Param(int, 360, "the picture's height in pixels"),
        "max_fps": Param(float, 15.0, "most pictures drawn a second (poses beyond are skipped, counted)"),
        "quality": Param(int, 80, "JPEG quality"),
        "poll_ms": Param(int, 20, "the page's pause between two pictures"),
    }

    def setup(self) -> None:
        if not 0 <= self.p["port"] < 65536:
            raise ValueError(f"parameter port must be 0..65535, got {self.p['port']}")
        if self.p["height"] < 64:
            raise ValueError(f"parameter height must be at least 64 pixels, got {self.p['height']}")
        if not self.p["max_fps"] > 0:
            raise ValueError(f"parameter max_fps must be > 0, got {self.p['max_fps']}")
        self.lock = threading.Lock()
        self.pairs: deque = deque(maxlen=30)   # (stamp, left, right) of the newest preview pairs
        self.body_text, self.body = None, None
        self.drawn = self.skipped = 0
        self.stamp = None
        self.last_draw = -np.inf
        h = self.p["height"]
        self.jpeg = _jpeg(self._waiting(h), self.p["quality"])
        try:
            self.server = ThreadingHTTPServer((self.p["host"], self.p["port"]), self._handler())
        except OSError as e:   # the port taken (another take's view): any free one, said in the log
            if not self.p["port"]:
                raise OSError(f"parameter host {self.p['host']!r}: {e}") from None
            self.log.warning("port %d on %s: %s; taking a free one", self.p["port"], self.p["host"], e)
            self.server = ThreadingHTTPServer((self.p["host"], 0), self._handler())
        self.server.daemon_threads = True
        host, port = self.server.server_address[:2]
        self.url = f"http://{host}:{port}/"
        threading.Thread(target=self.server.serve_forever, name="live_view http", daemon=True).start()
        self.log.info("live view on %s", self.url)

    @staticmethod
    def _waiting(h: int) -> np.ndarray:
        import cv2

        img = np.full((h, h, 3), 48, np.uint8)
        cv2.putText(img, "waiting for the first pose", (10, h // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (220, 220, 220), 1)
        return img

    def _handler(self):
        view = self
        page = PAGE.format(title=f"mocap live view ({self.id})", poll_ms=int(self.p["poll_ms"])).encode()

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 (http.server's name)
                path = self.path.split("?", 1)[0]
                if path == "/":
                    body, kind = page, "text/html; charset=utf-8"
                elif path == "/frame.jpg":
                    with view.lock:
                        body = view.jpeg
                    kind = "image/jpeg"
                elif path == "/status.json":
                    with view.lock:
                        body = json.dumps({"poses": view.drawn, "stamp": view.stamp, "url": view.url}).encode()
                    kind = "application/json"
                else:
                    self.send_error(404, f"no {path} here (/, /frame.jpg, /status.json)")
                    return
                self.send_response(200)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, fmt, *args):   # the node's log stays the node's
                pass

        return Handler

    def _body(self, msg: BodyPoseFrame, topic: str):
        from motion.body.full import FullBody

        if msg.body != self.body_text or self.body is None:
            full = full_body_of(json.loads(msg.body), f"{topic} seq {msg.seq} body") if msg.body else None
            if full is None:
                self.log.warning("%s seq %d: no bone lengths in the pose; drawing the default body", topic, msg.seq)
            self.body, self.body_text = full or FullBody(), msg.body
        return self.body

    def _pair_at(self, stamp: float):
        if not self.pairs:
            return None, None
        k = int(np.argmin([abs(p[0] - stamp) for p in self.pairs]))
        h = self.p["height"]
        return _to_height(self.pairs[k][1], h), _to_height(self.pairs[k][2], h)

    def on_message(self, input_name: str, msg) -> None:
        if isinstance(msg, StereoFrame):
            # scaled when drawn: most camera pictures are never drawn (max_fps), and scaling each
            # one as it came took half this node's CPU in the live graph
            self.pairs.append((float(msg.stamp), np.asarray(msg.left), np.asarray(msg.right)))
            return
        from motion.body.full import HUMANOID_JOINTS, HUMANOID_PARENTS, full_body_fk
        from viz.video import render_body_frame

        topic = self._subs[input_name].topic if input_name in self._subs else input_name
        if list(msg.joints) != list(HUMANOID_JOINTS):
            raise ValueError(f"{topic} seq {msg.seq}: joints {list(msg.joints)} are not the humanoid skeleton's")
        body = self._body(msg, topic)
        now = time.monotonic()
        if now - self.last_draw < 1.0 / self.p["max_fps"]:
            self.skipped += len(msg.stamps)
            return
        root = np.asarray(msg.root_position, np.float64)[-1:]
        rot = np.asarray(msg.rotations, np.float64)[-1:]
        ok = np.asarray(msg.valid, bool)[-1]
        rot = np.where(ok[None, :, None], rot, 0.0)     # a joint not valid drawn at rest rather than lost
        t = float(msg.stamps[-1])
        pos = full_body_fk(root, rot, body)[0] if np.isfinite(root).all() else np.full((len(HUMANOID_JOINTS), 3), np.nan)
        h = self.p["height"]
        figure = render_body_frame(pos, list(HUMANOID_JOINTS), list(HUMANOID_PARENTS), size=(h, h), time=t,
                                   figure_height=float(np.nanmax(pos[:, 1])) + 0.1 if np.isfinite(pos).any() else 1.8)
        left, right = self._pair_at(t)
        jpeg = _jpeg(compose(figure, left, right), self.p["quality"])
        with self.lock:
            self.jpeg, self.stamp = jpeg, t
            self.drawn += 1
        self.skipped += len(msg.stamps) - 1
        self.last_draw = now

    def on_end(self) -> None:
        self.log.info("live view: %d pose(s) drawn, %d skipped (max_fps %g), served on %s", self.drawn, self.skipped,
                      self.p["max_fps"], self.url)
        self.server.shutdown()
        self.server.server_close()


if __name__ == "__main__":
    raise SystemExit(main(LiveView))
