"""Listen for the VMC protocol as an animation app would, to check what a graph's vmc_sender sends
without the app (or beside it on another port).

    python -m tools.vmc_listen [--host 127.0.0.1] [--port 39539] [--seconds S]

Once a second: the frames (bundles) received, how many were whole (the root, every bone of the
humanoid skeleton, the time), the hips' position and the frames' time; bad messages are named
(address, bone, argument). Ends after --seconds or on Ctrl-C. `VmcReceiver` is the same listener
for tests and benchmarks: python-osc's ThreadingOSCUDPServer, one motion.formats.vmc.VmcFrame per
bundle.
"""
from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from motion.formats import vmc  # noqa: E402


# Datagrams a take played flat out sends faster than a receiver starved of the CPU reads them (a
# loaded machine lost 46 of 327 bundles with the default 208 KiB): 8 MiB holds a few thousand bundles.
RECEIVE_BUFFER_BYTES = 8 << 20


def _room_for_bursts(sock) -> None:
    """Enlarge a UDP socket's receive buffer (root may pass the system's cap: SO_RCVBUFFORCE)."""
    import socket

    for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, RECEIVE_BUFFER_BYTES)
            return
        except OSError:
            continue


class VmcReceiver:
    """A VMC receiver on a python-osc ThreadingOSCUDPServer (port 0: an ephemeral one): one
    VmcFrame per bundle in `frames`, the error of each bundle that could not be read in `bad`,
    each bundle's addresses in `addresses`.

    The server handles each datagram in a thread of its own and calls the handler per message in
    the bundle's order: the messages of one thread up to /VMC/Ext/T are one bundle's (a frame sent
    as separate datagrams would arrive in several threads and never make a whole frame)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0):
        from pythonosc.dispatcher import Dispatcher
        from pythonosc.osc_server import ThreadingOSCUDPServer

        self.frames: list[vmc.VmcFrame] = []
        self.bad: list[str] = []
        self.addresses: list[list[str]] = []
        self._open: dict[int, list] = {}
        self._lock = threading.Lock()
        d = Dispatcher()
        d.set_default_handler(self._on_message)
        self.server = ThreadingOSCUDPServer((host, port), d)
        _room_for_bursts(self.server.socket)
        self.port = self.server.server_address[1]
        self._thread = threading.Thread(target=self.server.serve_forever, daemon=True)

    def _on_message(self, address, *args):
        with self._lock:
            msgs = self._open.setdefault(threading.get_ident(), [])
            msgs.append((address, args))
            if address != vmc.TIME_ADDRESS:
                return
            del self._open[threading.get_ident()]
            self.addresses.append([a for a, _ in msgs])
            try:
                self.frames.append(vmc.read_frame(msgs))
            except vmc.VmcError as e:
                self.bad.append(str(e))

    def whole(self, frame: vmc.VmcFrame) -> bool:
        """The frame has the root and every bone of the humanoid skeleton."""
        return frame.root is not None and all(b in frame.bones for b in vmc.BONE_NAMES)

    def wait_for(self, n: int, timeout_s: float = 10.0) -> list[vmc.VmcFrame]:
        """The frames received, by time, once there are `n` (or after `timeout_s`)."""
        deadline = time.monotonic() + timeout_s
        while len(self.frames) < n and time.monotonic() < deadline:
            time.sleep(0.05)
        with self._lock:
            return sorted(self.frames, key=lambda f: f.time_s)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self.server.shutdown()
        self.server.server_close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.vmc_listen", description=__doc__.strip().splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1", help="the address to listen on (0.0.0.0: every interface)")
    ap.add_argument("--port", type=int, default=vmc.DEFAULT_PORT)
    ap.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: at Ctrl-C)")
    a = ap.parse_args(argv)
    try:
        rx = VmcReceiver(a.host, a.port)
    except OSError as e:
        print(f"cannot listen on {a.host}:{a.port}: {e}", file=sys.stderr)
        return 1
    start, seen, bad_seen = time.monotonic(), 0, 0
    print(f"listening for VMC on {a.host}:{rx.port}", flush=True)
    with rx:
        try:
            while not a.seconds or time.monotonic() - start < a.seconds:
                time.sleep(1.0)
                frames, bad = rx.frames[seen:], rx.bad[bad_seen:]
                seen, bad_seen = seen + len(frames), bad_seen + len(bad)
                for b in bad[:3]:
                    print(f"bad: {b}", flush=True)
                if frames:
                    last = frames[-1]
                    hips = vmc.vmc_world_positions(last)[0] if rx.whole(last) else None
                    print(f"{len(frames)} frame(s)/s, {sum(rx.whole(f) for f in frames)} whole; t {last.time_s:.3f} s"
                          + ("" if hips is None else f", hips at {hips.round(3).tolist()} m"), flush=True)
        except KeyboardInterrupt:
            pass
    print(f"{seen} frame(s) received, {bad_seen} bad")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
