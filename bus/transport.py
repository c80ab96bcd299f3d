"""PUB/SUB transport: one publisher per node, per-input delivery modes, readiness, CURVE over TCP.

Each publishing node binds two XPUB sockets:
- *reliable*: `XPUB_NODROP`, so a full pipe blocks the sender (back-pressure) instead of dropping:
  offline runs and replays are lossless.
- *latest*: a plain XPUB with a small high-water mark; a slow subscriber loses the oldest frames
  (the subscriber keeps a bounded deque and drains it), the sender never waits: live capture.
Both are XPUB so the publisher sees subscriptions: a node does not publish its first message
until every subscriber the graph expects has subscribed (the slow-joiner problem), and it sends
on a socket only while somebody listens to that topic there.

Every received message's `seq` is checked against the last one per topic: gaps and drops are
counted (`InputStats`), never silent.
"""
from __future__ import annotations

import collections
import os
import time
from dataclasses import dataclass, field

import zmq

from msgs import topic_frame

RELIABLE, LATEST = "reliable", "latest"
RELIABLE_HWM = 1000  # messages per pipe before back-pressure
LATEST_HWM = 4


@dataclass
class CurveKeys:
    """CURVE keys for tcp:// graphs: every publisher is a server with the graph's server key."""

    server_public: bytes
    server_secret: bytes
    client_public: bytes
    client_secret: bytes
    public_keys_dir: str

    @classmethod
    def load_or_create(cls, keys_dir: str) -> "CurveKeys":
        import zmq.auth

        os.makedirs(keys_dir, exist_ok=True)
        pub_dir = os.path.join(keys_dir, "public")
        os.makedirs(pub_dir, exist_ok=True)
        for name in ("server", "client"):
            if not os.path.exists(os.path.join(keys_dir, f"{name}.key_secret")):
                zmq.auth.create_certificates(keys_dir, name)
                os.replace(os.path.join(keys_dir, f"{name}.key"), os.path.join(pub_dir, f"{name}.key"))
        sp, ss = zmq.auth.load_certificate(os.path.join(keys_dir, "server.key_secret"))
        cp, cs = zmq.auth.load_certificate(os.path.join(keys_dir, "client.key_secret"))
        return cls(sp, ss, cp, cs, pub_dir)


_authenticators: dict = {}


def _secure_server(ctx: zmq.Context, sock: zmq.Socket, keys: CurveKeys | None):
    if keys is None:
        return
    if id(ctx) not in _authenticators:
        from zmq.auth.thread import ThreadAuthenticator

        auth = ThreadAuthenticator(ctx)
        auth.start()
        auth.configure_curve(domain="*", location=keys.public_keys_dir)
        _authenticators[id(ctx)] = auth
    sock.curve_secretkey = keys.server_secret
    sock.curve_publickey = keys.server_public
    sock.curve_server = True


def _secure_client(sock: zmq.Socket, keys: CurveKeys | None):
    if keys is None:
        return
    sock.curve_serverkey = keys.server_public
    sock.curve_publickey = keys.client_public
    sock.curve_secretkey = keys.client_secret


class Publisher:
    """The two XPUB sockets of one node id; `send` goes to each socket with a listener."""

    def __init__(self, ctx: zmq.Context, reliable_endpoint: str, latest_endpoint: str,
                 keys: CurveKeys | None = None):
        self.sockets = {}
        for mode, ep in ((RELIABLE, reliable_endpoint), (LATEST, latest_endpoint)):
            s = ctx.socket(zmq.XPUB)
            s.setsockopt(zmq.XPUB_VERBOSER, 1)  # every (un)subscription, so we can count them
            if mode == RELIABLE:
                s.setsockopt(zmq.XPUB_NODROP, 1)
                s.sndhwm = RELIABLE_HWM
            else:
                s.sndhwm = LATEST_HWM
            s.linger = 10_000
            _secure_server(ctx, s, keys)
            s.bind(ep)
            self.sockets[mode] = s
        self.subscribers = {RELIABLE: collections.Counter(), LATEST: collections.Counter()}
        self._last_poll = 0.0
        self.stop_requested = lambda: False

    def poll_subscriptions(self) -> None:
        for mode, s in self.sockets.items():
            while True:
                try:
                    ev = s.recv(zmq.NOBLOCK)
                except zmq.Again:
                    break
                if ev and ev[0] in (0, 1):
                    self.subscribers[mode][ev[1:]] += 1 if ev[0] == 1 else -1
        self._last_poll = time.monotonic()

    def count(self, topic: str, mode: str) -> int:
        return self.subscribers[mode][topic_frame(topic)]

    def wait_for(self, expected: dict, timeout: float, stop=lambda: False) -> dict:
        """Wait until each (topic, mode) has its expected subscriber count; returns the shortfall."""
        deadline = time.monotonic() + timeout
        while True:
            self.poll_subscriptions()
            short = {k: n - self.count(*k) for k, n in expected.items() if self.count(*k) < n}
            if not short or time.monotonic() > deadline or stop():
                return short
            time.sleep(0.005)

    def send(self, topic: str, frames: list) -> None:
        if time.monotonic() - self._last_poll > 0.05:
            self.poll_subscriptions()
        key = topic_frame(topic)
        big = sum(len(memoryview(f)) if not isinstance(f, bytes) else len(f) for f in frames) > 65536
        for mode, s in self.sockets.items():
            if self.subscribers[mode][key] <= 0:
                continue
            if mode == RELIABLE:
                self._send_blocking(s, frames, big)
            else:
                try:
                    s.send_multipart(frames, flags=zmq.NOBLOCK, copy=not big)
                except zmq.Again:
                    pass  # latest: never wait; the subscriber sees the gap in seq

    def _send_blocking(self, s: zmq.Socket, frames: list, big: bool) -> None:
        # Back-pressure: wait while the pipe is full, but wake up to honour a stop request.
        while True:
            try:
                s.send_multipart(frames, flags=zmq.NOBLOCK, copy=not big)
                return
            except zmq.Again:
                if self.stop_requested():
                    raise
                s.poll(100, zmq.POLLOUT)
                self.poll_subscriptions()

    def close(self, linger_ms: int = 10_000) -> None:
        for s in self.sockets.values():
            s.close(linger=linger_ms)


@dataclass
class InputStats:
    topic: str
    mode: str
    received: int = 0
    frames: int = 0
    last_seq: int = -1
    first_seq: int = -1
    gaps: int = 0          # seq jumps seen
    missing: int = 0       # messages lost inside those jumps
    dropped: int = 0       # discarded here by a 'latest' queue
    malformed: int = 0
    restarts: int = 0      # publisher restarted (seq went back)
    eos: bool = False

    def observe(self, seq: int) -> int:
        """Record a seq; returns how many messages were skipped before it (0 = in order)."""
        skipped = 0
        if self.last_seq < 0 and self.first_seq < 0:
            self.first_seq = seq
        elif seq > self.last_seq + 1:
            skipped = seq - self.last_seq - 1
            self.gaps += 1
            self.missing += skipped
        elif seq <= self.last_seq:
            self.restarts += 1
        self.last_seq = seq
        self.received += 1
        return skipped

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items()}


class Subscription:
    """One input of a node: a SUB socket on its publisher's endpoint for one topic."""

    def __init__(self, ctx: zmq.Context, name: str, topic: str, endpoint: str, mode: str = RELIABLE,
                 queue: int = 2, keys: CurveKeys | None = None, hwm: int | None = None):
        self.name, self.topic, self.mode = name, topic, mode
        s = ctx.socket(zmq.SUB)
        s.rcvhwm = hwm if hwm is not None else RELIABLE_HWM if mode == RELIABLE else max(queue, 1)
        s.linger = 0
        _secure_client(s, keys)
        s.connect(endpoint)
        s.setsockopt(zmq.SUBSCRIBE, topic_frame(topic))
        self.socket = s
        self.stats = InputStats(topic, mode)
        self.queue: collections.deque = collections.deque(maxlen=max(queue, 1))

    def recv_ready(self, limit: int = 64) -> list:
        """Frames lists available now. A 'latest' input keeps only the newest `queue` of them."""
        out = []
        for _ in range(limit if self.mode == RELIABLE else 1 << 30):
            try:
                out.append(self.socket.recv_multipart(zmq.NOBLOCK, copy=False))
            except zmq.Again:
                break
        if self.mode == LATEST:
            for fr in out:
                if len(self.queue) == self.queue.maxlen:
                    self.stats.dropped += 1
                self.queue.append(fr)
            out = list(self.queue)
            self.queue.clear()
        return out

    def close(self) -> None:
        self.socket.close(linger=0)
