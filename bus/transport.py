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
counted (`InputStats`), never silent. End-of-stream is never dropped, not even on a latest
socket (`Publisher.send_final` and `drain` repeat it there until it is taken), and a publisher
leaves only when its subscribers have unsubscribed after their end-of-stream (`drain`).

Frames go out through `send_frames`: small ones (bytes) are copied into ZeroMQ, big arrays
(images) are sent from the array's own memory, without a copy.
"""
from __future__ import annotations

import collections
import os
import time
from dataclasses import dataclass
from typing import ClassVar

import zmq

from msgs import topic_frame

RELIABLE, LATEST = "reliable", "latest"
_NB = int(zmq.NOBLOCK)
_MORE = int(zmq.SNDMORE)


def send_frames(sock: zmq.Socket, frames) -> None:
    """Send one multipart message without waiting: zmq.Again when there is no room (then nothing
    was sent). Faster than pyzmq's send_multipart (no per-frame type checks, plain int flags).
    Only the first frame can meet a full pipe: ZeroMQ takes the rest of a message it has begun."""
    last = len(frames) - 1
    send = sock.send
    f = frames[0]
    send(f, _NB | _MORE if last else _NB, copy=f.__class__ is bytes)
    for i in range(1, last + 1):
        f = frames[i]
        # bytes (small by construction) are copied; arrays go zero-copy above pyzmq's threshold
        send(f, _MORE if i < last else 0, copy=f.__class__ is bytes)


def recv_frames(sock: zmq.Socket) -> list:
    """One multipart message as zmq.Frames, without waiting (zmq.Again when none is there)."""
    f = sock.recv(_NB, copy=False)
    out = [f]
    while f.more:
        f = sock.recv(_NB, copy=False)
        out.append(f)
    return out
RELIABLE_HWM = 1000  # messages per pipe before back-pressure
LATEST_HWM = 4
# A latest input's socket takes up to this many messages off the wire as they come, so the newest is
# the one waiting when the node looks (Subscription.recv_ready keeps the newest `queue`). With the
# socket holding only `queue` (1 for a detector), the rest waited in the publisher's pipe (LATEST_HWM)
# and a detector took each image about 4 of its own frame times late, the newer ones dropped
# (bench/RESULTS.md "Live: where glass-to-pose goes (issue #28)").
LATEST_RCVHWM = 8
LATEST_DRAIN_S = 10.0  # at exit, how long to wait for latest subscribers to take end-of-stream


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

        pub_dir = os.path.join(keys_dir, "public")
        if not os.path.exists(os.path.join(keys_dir, "client.key_secret")):
            # Made in a private directory and renamed into place in one step, so processes that
            # start together all end up with the same keys (the loser of the race uses the winner's).
            import shutil
            import tempfile

            tmp = tempfile.mkdtemp(prefix=".keys-", dir=os.path.dirname(os.path.abspath(keys_dir)))
            os.makedirs(os.path.join(tmp, "public"))
            for name in ("server", "client"):
                zmq.auth.create_certificates(tmp, name)
                os.replace(os.path.join(tmp, f"{name}.key"), os.path.join(tmp, "public", f"{name}.key"))
            for name in ("server", "client"):
                os.chmod(os.path.join(tmp, f"{name}.key_secret"), 0o600)
            try:
                os.rename(tmp, keys_dir)  # atomic; fails when keys_dir exists and is not empty
            except OSError:
                shutil.rmtree(tmp, ignore_errors=True)
        elif not os.path.isdir(pub_dir):
            raise ValueError(f"{keys_dir}: CURVE keys without their public/ directory")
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


def stop_authenticator(ctx: zmq.Context) -> None:
    """Stop the CURVE authenticator thread of a context (before destroying the context)."""
    auth = _authenticators.pop(id(ctx), None)
    if auth is not None:
        auth.stop()


def _secure_client(sock: zmq.Socket, keys: CurveKeys | None):
    if keys is None:
        return
    sock.curve_serverkey = keys.server_public
    sock.curve_publickey = keys.client_public
    sock.curve_secretkey = keys.client_secret


def bind_with_retry(sock: zmq.Socket, endpoint: str, wait_s: float = 5.0) -> None:
    """Bind, waiting up to `wait_s` while the address is in use. A tcp port inside the kernel's
    ephemeral range can be held for a moment by some process's outgoing connection (or a
    reconnecting client's self-connect); that clears in well under a second, a real conflict does
    not. The error names the endpoint."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            sock.bind(endpoint)
            return
        except zmq.ZMQError as e:
            if e.errno != zmq.EADDRINUSE or time.monotonic() > deadline:
                raise zmq.ZMQError(e.errno, f"cannot bind {endpoint}: {e.strerror}") from e
            time.sleep(0.1)


class Publisher:
    """The two XPUB sockets of one node id; `send` goes to each socket with a listener."""

    def __init__(self, ctx: zmq.Context, reliable_endpoint: str, latest_endpoint: str,
                 keys: CurveKeys | None = None, reliable_hwm: int = RELIABLE_HWM):
        self.sockets = {}
        for mode, ep in ((RELIABLE, reliable_endpoint), (LATEST, latest_endpoint)):
            s = ctx.socket(zmq.XPUB)
            s.setsockopt(zmq.XPUB_VERBOSER, 1)  # every (un)subscription, so we can count them
            if mode == RELIABLE:
                s.setsockopt(zmq.XPUB_NODROP, 1)
                s.sndhwm = reliable_hwm
            else:
                s.sndhwm = LATEST_HWM
            s.linger = 10_000
            _secure_server(ctx, s, keys)
            try:
                bind_with_retry(s, ep)
            except zmq.ZMQError:
                for t in (*self.sockets.values(), s):
                    t.close(linger=0)
                raise
            self.sockets[mode] = s
        self.subscribers = {RELIABLE: collections.Counter(), LATEST: collections.Counter()}
        self._last_poll = 0.0
        self._final: dict = {}  # topic -> end-of-stream frames (re-sent on latest by drain)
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
        """Send one message: blocking (back-pressure) on reliable, never waiting on latest."""
        now = time.monotonic()
        if now - self._last_poll > 0.05:
            self.poll_subscriptions()
        key = topic_frame(topic)
        if self.subscribers[RELIABLE][key] > 0:
            self._send_blocking(self.sockets[RELIABLE], frames)
        if self.subscribers[LATEST][key] > 0:
            # latest: never wait; a full pipe drops here and the subscriber sees the gap in seq
            try:
                send_frames(self.sockets[LATEST], frames)
            except zmq.Again:
                pass

    def send_final(self, topic: str, frames: list) -> None:
        """Send end-of-stream: blocking on reliable; on latest it is also kept and sent again by
        `drain` until every latest subscriber has taken it. (A lossy XPUB that has dropped for a
        full pipe stops writing to it until the reader catches up, and a message sent meanwhile
        "succeeds" without reaching it: a single send cannot be trusted there.)"""
        self.poll_subscriptions()
        key = topic_frame(topic)
        if self.subscribers[RELIABLE][key] > 0:
            self._send_blocking(self.sockets[RELIABLE], frames)
        self._final[topic] = frames
        if self.subscribers[LATEST][key] > 0:
            try:
                send_frames(self.sockets[LATEST], frames)
            except zmq.Again:
                pass  # drain sends it again

    def _send_blocking(self, s: zmq.Socket, frames: list) -> None:
        # Back-pressure: wait while the pipe is full, but wake up to honour a stop request.
        while True:
            try:
                send_frames(s, frames)
                return
            except zmq.Again:
                if self.stop_requested():
                    raise
                s.poll(100, zmq.POLLOUT)
                self.poll_subscriptions()

    def drain(self, topics, stop=lambda: False, latest_timeout_s: float = LATEST_DRAIN_S) -> dict:
        """Wait until every subscriber of `topics` has gone; returns those still there.

        A consumer unsubscribes when it has received a topic's end-of-stream (or its pipe goes
        when it exits or dies), so once a topic has no subscribers left, everything sent on it
        has been delivered. ZeroMQ alone cannot promise that: a process that exits with messages
        still queued loses them, linger or not. Reliable subscribers are waited for as long as it
        takes (unless `stop()`), latest ones at most `latest_timeout_s`.
        """
        keys = [topic_frame(t) for t in topics]
        deadline = time.monotonic() + latest_timeout_s
        poller = zmq.Poller()
        for s in self.sockets.values():
            poller.register(s, zmq.POLLIN)
        last_resend = time.monotonic()
        while True:
            self.poll_subscriptions()
            left = {(k[:-1].decode(), mode): self.subscribers[mode][k] for mode in (RELIABLE, LATEST)
                    for k in keys if self.subscribers[mode][k] > 0}
            reliable_left = any(mode == RELIABLE for _, mode in left)
            if not left or (not reliable_left and time.monotonic() > deadline) or stop():
                return left
            if time.monotonic() - last_resend > 0.1:
                last_resend = time.monotonic()
                for (topic, mode) in left:
                    if mode == LATEST and topic in self._final:
                        try:
                            send_frames(self.sockets[LATEST], self._final[topic])
                        except zmq.Again:
                            pass
            poller.poll(50)

    def close(self, linger_ms: int = 1000) -> None:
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
    stale: int = 0         # skipped: more than the input's max_lag_s behind a newer one (bus.node)
    malformed: int = 0
    restarts: int = 0      # publisher restarted (seq went back)
    eos: bool = False
    # the counters a summary names when they are not zero (the node's line, the supervisor's)
    ISSUES: ClassVar[tuple] = ("missing", "dropped", "stale", "malformed", "restarts")

    def observe(self, seq: int, discarded: int = 0) -> int:
        """Record a seq; returns how many messages were lost in transport before it (0 = in order).

        `discarded`: messages this input's latest queue dropped since the last observed one; they
        are part of the jump in seq but counted as `dropped`, not `missing`.
        """
        skipped = 0
        if self.last_seq < 0 and self.first_seq < 0:
            self.first_seq = seq
            if seq > 0:  # the stream began before we joined (a late start or a respawn)
                skipped = max(seq - discarded, 0)
        elif seq > self.last_seq + 1:
            skipped = max(seq - self.last_seq - 1 - discarded, 0)
        elif seq <= self.last_seq:
            self.restarts += 1
        if skipped:
            self.gaps += 1
            self.missing += skipped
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
        s.rcvhwm = hwm if hwm is not None else RELIABLE_HWM if mode == RELIABLE else max(queue, LATEST_RCVHWM)
        s.linger = 0
        _secure_client(s, keys)
        s.connect(endpoint)
        s.setsockopt(zmq.SUBSCRIBE, topic_frame(topic))
        self.socket = s
        self.stats = InputStats(topic, mode)
        self.queue: collections.deque = collections.deque(maxlen=max(queue, 1))
        self.discarded = 0  # dropped by the latest queue since the last message handed out

    def recv_ready(self, limit: int = 64) -> list:
        """Frames lists available now. A 'latest' input keeps only the newest `queue` of them."""
        out = []
        sock = self.socket
        if self.mode == RELIABLE:
            for _ in range(limit):
                try:
                    out.append(recv_frames(sock))
                except zmq.Again:
                    break
            return out
        q = self.queue
        while True:
            try:
                fr = recv_frames(sock)
            except zmq.Again:
                break
            if len(q) == q.maxlen:
                self.stats.dropped += 1
                self.discarded += 1
            q.append(fr)
        out = list(q)
        q.clear()
        return out

    def unsubscribe(self) -> None:
        """After end-of-stream: tells the publisher this subscriber has everything (see drain)."""
        try:
            self.socket.setsockopt(zmq.UNSUBSCRIBE, topic_frame(self.topic))
        except zmq.ZMQError:
            pass

    def close(self) -> None:
        self.socket.close(linger=0)


class LocalSubscription:
    """An input whose publisher runs in the same process (bus.container): no socket; its publisher
    hands each message's frames over (Container.hand_over), and they are decoded and counted as any
    input's (InputStats)."""

    socket = None

    def __init__(self, name: str, topic: str, mode: str = RELIABLE):
        self.name, self.topic, self.mode = name, topic, mode
        self.stats = InputStats(topic, mode)
        self.discarded = 0

    def recv_ready(self, limit: int = 64) -> list:
        return []

    def unsubscribe(self) -> None:
        pass

    def close(self) -> None:
        pass
