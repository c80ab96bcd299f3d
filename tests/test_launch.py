"""launch.py end to end: a killed node, Ctrl-C, replay, and the bag and topic tools on live graphs."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from bus.harness import GraphProcess
from bus.record import McapLog, log_summary, read_log
from motion.formats.tables import format_positions_csv

ROOT = Path(__file__).resolve().parents[1]


def clip_csv(path: Path, n: int) -> Path:
    t = np.arange(n) / 60.0
    pos = np.cumsum(np.random.default_rng(n).normal(scale=0.01, size=(n, 5, 3)), axis=0) + [0, 1, 0]
    path.write_text(format_positions_csv(t, pos))
    return path


def chain(tmp_path: Path, n: int, speed: float, block: int = 1, method: str = "none") -> Path:
    """src -> a -> b, a positions clip of n frames at 60 Hz played at `speed`."""
    csv = clip_csv(tmp_path / f"clip{n}.csv", n)
    g = tmp_path / "chain.yaml"
    g.write_text(f"""\
nodes:
  - id: src
    type: positions_source
    params: {{path: {csv}, block: {block}, speed: {speed}}}
    outputs: {{effectors: EffectorFrame}}
  - id: a
    type: smoother
    params: {{method: {method}}}
    inputs: {{effectors: src/effectors}}
    outputs: {{effectors: EffectorFrame}}
  - id: b
    type: smoother
    inputs: {{effectors: a/effectors}}
    outputs: {{effectors: EffectorFrame}}
""")
    return g


def tagged_pids(tag: str) -> list[int]:
    """Processes whose environment carries the tag (children inherit it, orphans keep it)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            env = (d / "environ").read_bytes()
            state = next((ln for ln in (d / "status").read_text().splitlines() if ln.startswith("State:")), "")
        except OSError:
            continue
        if f"MOCAP_TEST_TAG={tag}".encode() in env.split(b"\0") and "zombie" not in state:
            out.append(int(d.name))
    return out


def run_tool(home: Path, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ, MOCAP_HOME=str(home)))


def test_sigkill_of_a_middle_node_is_respawned_and_the_gap_reported(tmp_path):
    n = 300  # 5 s at 60 Hz
    log = tmp_path / "run.mcap"
    with GraphProcess(chain(tmp_path, n, speed=1.0), "--record", str(log), "--no-progress",
                      home=tmp_path / "home") as g:
        info = g.wait_announced()
        g.wait_until(lambda: g.sent("a", "effectors") >= 20, what="a's 20th message")
        os.kill(info["nodes"]["a"]["pid"], signal.SIGKILL)
        g.wait_until(lambda: (g.refresh() or {}).get("nodes", {}).get("a", {}).get("pid") != info["nodes"]["a"]["pid"],
                     what="a's respawn")
        status = g.wait(120)
        out = g.output()
    assert status == 3, out  # the run completed, but a node died: a degraded take (launch.py), not a clean one
    assert "[supervisor] a died (signal SIGKILL); respawning in 0.5 s" in out
    assert "[supervisor] respawning a (restart 1)" in out
    m = re.search(r"\[supervisor\] gap: a missed (\d+) message\(s\) on src/effectors while down \(seq (\d+)\.\.(\d+)\)",
                  out)
    assert m, out
    missed, first, last = map(int, m.groups())
    assert missed == last - first + 1 > 0
    assert "a: died 1 time(s), restarted 1" in out and f"gap: a missed {missed} message(s)" in out  # summary
    # Exact accounting, seq by seq: the recorder got every source message; a published one
    # message per message it handled, so what a published (received, or lost in its send queue
    # when it was killed: a gap of a/effectors) and what it missed add up to the source's stream;
    # and b accounts for every message a published.
    s = log_summary(str(log))["topics"]
    assert s["src/effectors"]["count"] == n and s["src/effectors"]["missing"] == 0
    a_out = s["a/effectors"]
    published_by_a = a_out["count"] + a_out["missing"]
    assert published_by_a + missed == n
    seqs = [lm.msg.seq for lm in read_log(str(log), {"a/effectors"})]
    assert seqs == sorted(set(seqs))  # the respawn went on at the next seq: no seq twice
    b_missing = re.search(r"b\.effectors \(a/effectors\): received \d+, missing (\d+)", out)
    assert s["b/effectors"]["count"] + (int(b_missing.group(1)) if b_missing else 0) == published_by_a


def test_sigint_leaves_no_process_and_a_readable_recording(tmp_path):
    tag = uuid.uuid4().hex
    log = tmp_path / "run.mcap"
    with GraphProcess(chain(tmp_path, 600, speed=1.0), "--record", str(log), "--no-progress",
                      home=tmp_path / "home", env={"MOCAP_TEST_TAG": tag}) as g:
        g.wait_announced()
        g.wait_until(lambda: g.sent("b", "effectors") >= 10, what="b's 10th message")
        assert len(tagged_pids(tag)) == 5  # launch.py, src, a, b, the recorder
        g.proc.send_signal(signal.SIGINT)
        status = g.wait(60)
        out = g.output()
    assert status == 130, out
    assert "[supervisor] SIGINT: stopping" in out
    deadline = time.monotonic() + 5
    while tagged_pids(tag) and time.monotonic() < deadline:  # (exiting processes take a moment)
        time.sleep(0.05)
    assert tagged_pids(tag) == []
    msgs = list(read_log(str(log)))
    counts = {t: sum(1 for lm in msgs if lm.topic == t and lm.msg.TYPE != "EndOfStream") for t in
              ("src/effectors", "a/effectors", "b/effectors")}
    assert 10 <= counts["b/effectors"] == counts["a/effectors"] == counts["src/effectors"] < 600
    assert all(any(lm.topic == t and lm.msg.TYPE == "EndOfStream" for lm in msgs) for t in counts)
    assert not (tmp_path / "home" / "runs" / f"{g.proc.pid}.json").exists()  # no stale announcement


def slow_chain(tmp_path: Path, n: int, speed: float, slow_params: str) -> Path:
    """src (a positions clip of n frames at 60 Hz played at `speed`) -> slow (tests.slow_flush_node,
    `slow_params` its YAML flow mapping's body) -> b (smoother)."""
    csv = clip_csv(tmp_path / "clip.csv", n)
    graph = tmp_path / "slow.yaml"
    graph.write_text(f"""\
nodes:
  - id: src
    type: positions_source
    params: {{path: {csv}, block: 1, speed: {speed}}}
    outputs: {{effectors: EffectorFrame}}
  - id: slow
    type: tests.slow_flush_node:SlowFlush
    params: {{{slow_params}}}
    inputs: {{effectors: src/effectors}}
    outputs: {{effectors: EffectorFrame}}
  - id: b
    type: smoother
    inputs: {{effectors: slow/effectors}}
    outputs: {{effectors: EffectorFrame}}
""")
    return graph


def logged_counts(log: Path) -> dict:
    """Data messages per topic of the chain's log (end-of-stream markers left out)."""
    msgs = list(read_log(str(log)))
    return {t: sum(1 for lm in msgs if lm.topic == t and lm.msg.TYPE != "EndOfStream") for t in
            ("src/effectors", "slow/effectors", "b/effectors")}


def test_a_node_killed_after_it_sent_its_output_has_not_missed_that_input(tmp_path):
    """SIGKILL while a stage is still busy with a message it has already passed on: the message
    counts as handled, not also among those it missed while down (CI saw a published + missed of
    301 for a stream of 300 when the kill fell between the send and the input's seq update)."""
    n = 120
    graph = slow_chain(tmp_path, n, 1.0, "flush_s: 0.0, pass_s: 0.3")
    log = tmp_path / "run.mcap"
    with GraphProcess(graph, "--record", str(log), "--no-progress", home=tmp_path / "home") as g:
        info = g.wait_announced()
        g.wait_until(lambda: g.sent("slow", "effectors") >= 3, what="slow's 3rd message")
        os.kill(info["nodes"]["slow"]["pid"], signal.SIGKILL)  # almost surely within its 0.3 s after a send
        status = g.wait(120)
        out = g.output()
    assert status == 3, out
    m = re.search(r"\[supervisor\] gap: slow missed (\d+) message\(s\) on src/effectors", out)
    assert m, out
    s = log_summary(str(log))["topics"]
    assert s["src/effectors"]["count"] == n
    published = s["slow/effectors"]["count"] + s["slow/effectors"]["missing"]
    assert published + int(m.group(1)) == n, (published, m.group(1))


def test_ctrl_c_waits_for_a_long_flush_and_loses_nothing(tmp_path):
    """Ctrl-C in a take whose stage takes 9 s over its flush (a long live take's spline or sink):
    the supervisor waits for it, says so, and every message the source sent reaches the end (the
    old fixed 5 s grace, then SIGTERM and SIGKILL 3 s later, lost the whole take of a 10-minute soak)."""
    graph = slow_chain(tmp_path, 600, 1.0, "flush_s: 9.0")
    log = tmp_path / "run.mcap"
    with GraphProcess(graph, "--record", str(log), "--no-progress", home=tmp_path / "home") as g:
        g.wait_announced()
        g.wait_sent("src", "effectors", 10)
        status = g.interrupt(90)
        out = g.output()
    assert status == 130, out
    assert "[supervisor] waiting for slow to flush the take" in out
    assert "SIGKILL" not in out
    counts = logged_counts(log)
    assert 10 <= counts["src/effectors"] == counts["slow/effectors"] == counts["b/effectors"] < 600, counts


def test_ctrl_c_waits_while_a_stage_works_through_its_backlog(tmp_path):
    """Ctrl-C while a stage is 10+ s behind its source (reliable input on a loaded machine): no
    node says "flushing" while it works through the backlog, but the supervisor waits as long as
    messages still move, and nothing is lost (a fixed grace from the stop SIGTERMed the stages
    mid-backlog, and a publisher then waited for consumers that had already finished: SIGKILL)."""
    graph = slow_chain(tmp_path, 2000, 4.0, "flush_s: 0.0, message_s: 0.1")
    log = tmp_path / "run.mcap"
    with GraphProcess(graph, "--record", str(log), "--no-progress", home=tmp_path / "home") as g:
        g.wait_announced()
        g.wait_sent("src", "effectors", 200)
        status = g.interrupt(120)
        out = g.output()
    assert status == 130, out
    assert "SIGKILL" not in out and "[slow] INFO done" in out and "[b] INFO done" in out, out
    counts = logged_counts(log)
    assert 200 <= counts["src/effectors"] == counts["slow/effectors"] == counts["b/effectors"] < 2000, counts


def test_a_live_stage_behind_its_source_skips_stale_frames_and_loses_no_tail(tmp_path):
    """A source played in time (it shares the capture clock) at 60 messages/s, a stage that takes
    50 ms a message, its input `max_lag_s: 0.5`: while the source runs, the stage skips a message
    more than 0.5 s behind the newest one waiting (counted as stale, not lost), so it keeps up;
    once the source has ended nothing is stale, and the queue's tail is all handled."""
    csv = clip_csv(tmp_path / "clip.csv", 360)
    graph = tmp_path / "stale.yaml"
    graph.write_text(f"""\
nodes:
  - id: src
    type: positions_source
    params: {{path: {csv}, block: 1, speed: 1.0}}
    outputs: {{effectors: EffectorFrame}}
  - id: slow
    type: tests.slow_flush_node:SlowFlush
    params: {{flush_s: 0.0, message_s: 0.05}}
    inputs: {{effectors: {{source: src/effectors, max_lag_s: 0.5}}}}
    outputs: {{effectors: EffectorFrame}}
""")
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(graph), "--no-progress"], capture_output=True,
                       text=True, timeout=120, env=dict(os.environ, MOCAP_HOME=str(tmp_path / "home")))
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    line = next(x for x in out.splitlines() if "[slow] INFO done" in x)
    received = int(line.split("received ")[1].split(",")[0].split(";")[0])
    stale = int(line.split("stale ")[1].split(";")[0].split(",")[0])
    sent = int(line.split("out slow/effectors: sent ")[1].split(";")[0])
    # every message the source sent was handled or skipped as stale; none went missing
    assert received + stale == 360 and sent == received and "missing" not in line, line
    # at 50 ms a message the stage can take at most 20 of the 60 a second: without skipping it would
    # end 6 s behind; it skipped most, but handled every tail message after the source ended
    assert stale > 50 and received > 60, line
    assert "stale" in out.split("[supervisor] drops and gaps:")[1], out


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A whole run of src -> a (butterworth) -> b, recorded."""
    d = tmp_path_factory.mktemp("recorded")
    graph = chain(d, 240, speed=0.0, block=60, method="butterworth")
    log = d / "run.mcap"
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(graph), "--record", str(log), "--quiet",
                        "--no-progress"], capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, MOCAP_HOME=str(d / "home")))
    assert r.returncode == 0, r.stderr
    return graph, log


def test_replay_of_a_node_reproduces_its_logged_outputs(recorded):
    graph, log = recorded
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(graph), "--only", "a", "--replay", str(log)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"replay of a from {log}: outputs identical to the log" in r.stdout


def test_replay_with_a_changed_parameter_reports_each_field(recorded):
    graph, log = recorded
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(graph), "--only", "a", "--replay", str(log),
                        "--set", "a.cutoff_hz=2.5"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "outputs differ from the log" in r.stdout
    m = re.search(r"a/effectors field positions: max difference ([0-9.e+-]+), first differing seq (\d+)", r.stdout)
    assert m, r.stdout
    assert float(m.group(1)) > 0 and int(m.group(2)) == 0
    assert "field stamps" not in r.stdout and "field valid" not in r.stdout  # only what changed


def test_bag_info_lists_topics_counts_rates_and_gaps(recorded):
    _, log = recorded
    r = run_tool(log.parent / "home", "tools.bag", "info", str(log))
    assert r.returncode == 0, r.stderr
    # the source sends 4 blocks of 60 frames; a (offline Butterworth) and b pass the clip on whole
    assert f"{log}: 3 topic(s), 6 message(s), duration" in r.stdout
    assert re.search(r"src/effectors\s+EffectorFrame\s+4\s+[0-9.]+\s+0\s+0\s+end-of-stream", r.stdout), r.stdout
    assert re.search(r"a/effectors\s+EffectorFrame\s+1\s+0\.00\s+0\s+0\s+end-of-stream", r.stdout), r.stdout
    r = run_tool(log.parent / "home", "tools.bag", "info", str(log), "--json")
    import json

    info = json.loads(r.stdout)
    assert info["topics"]["src/effectors"]["count"] == 4 and info["topics"]["src/effectors"]["gaps"] == 0


def test_bag_play_feeds_part_of_a_graph(recorded, tmp_path):
    """The logged source feeds `--only a,b`: a's and b's outputs equal the recorded ones."""
    graph, log = recorded
    home = tmp_path / "home"
    out_log = tmp_path / "played.mcap"
    with GraphProcess(graph, "--only", "a,b", "--record", str(out_log), "--no-progress", home=home) as g:
        info = g.wait_announced()
        assert info["external_inputs"] == ["src/effectors"]
        r = run_tool(home, "tools.bag", "play", str(log), "--topics", "src/effectors", "--speed", "0")
        assert r.returncode == 0, r.stderr
        assert "src/effectors: 4 message(s) played" in r.stderr
        assert g.wait(60) == 0, g.output()
    want = {t: [lm.msg for lm in read_log(str(log), {t})] for t in ("a/effectors", "b/effectors")}
    got = {t: [lm.msg for lm in read_log(str(out_log), {t})] for t in want}
    assert got == want


def test_bag_play_ends_a_topic_logged_with_no_message_but_its_end(recorded, tmp_path):
    """A topic that carried nothing in the recorded run (its end of stream only) is played as that end:
    the graph's input ends as it did then, though the log does not say the topic's type."""
    from msgs import EndOfStream

    graph, _ = recorded
    log = tmp_path / "empty.mcap"
    w = McapLog(str(log))
    w.write("src/effectors", EndOfStream(seq=0, last_seq=-1))
    w.close()
    home = tmp_path / "home"
    with GraphProcess(graph, "--only", "a,b", "--no-progress", home=home) as g:
        g.wait_announced()
        r = run_tool(home, "tools.bag", "play", str(log), "--topics", "src/effectors", "--speed", "0")
        assert r.returncode == 0, r.stderr
        assert "src/effectors: 0 message(s) played" in r.stderr
        g.wait(60)
        assert "done: in effectors (src/effectors): received 0" in g.output(), g.output()


def test_bag_play_refuses_a_topic_whose_publisher_runs(recorded, tmp_path):
    graph, log = recorded
    home = tmp_path / "home"
    with GraphProcess(graph, "--only", "src,a", "--no-progress", home=home) as g:
        g.wait_announced()
        r = run_tool(home, "tools.bag", "play", str(log), "--topics", "src/effectors")
        assert r.returncode == 1
        assert "its publisher 'src' is running" in r.stderr
        g.proc.send_signal(signal.SIGINT)
        g.wait(60)
    r = run_tool(home, "tools.bag", "play", str(log))
    assert r.returncode == 1 and "no running graph" in r.stderr


def test_topic_list_echo_and_hz_on_a_running_graph(tmp_path):
    home = tmp_path / "home"
    with GraphProcess(chain(tmp_path, 1800, speed=1.0), "--no-progress", home=home) as g:  # 30 s, stopped early
        info = g.wait_announced()
        r = run_tool(home, "tools.topic", "list")
        assert r.returncode == 0, r.stderr
        assert f"(supervisor {info['pid']}, ipc" in r.stdout
        assert re.search(r"a/effectors\s+EffectorFrame\s+publisher a \(running\); consumers: reliable 1", r.stdout)
        r = run_tool(home, "tools.topic", "echo", "a/effectors", "-n", "3")
        assert r.returncode == 0, r.stderr
        seqs = [int(s) for s in re.findall(r"^EffectorFrame\(seq=(\d+)", r.stdout, re.M)]
        assert len(seqs) == 3 and seqs == sorted(seqs)
        r = run_tool(home, "tools.topic", "--run", str(info["pid"]), "hz", "b/effectors", "--window", "0.5", "-n", "2")
        assert r.returncode == 0, r.stderr
        rates = [float(x) for x in re.findall(r"b/effectors: ([0-9.]+) msg/s published", r.stdout)]
        assert len(rates) == 2 and all(r > 0 for r in rates), r.stdout
        # introspection never held the graph back: every message still went through b
        g.proc.send_signal(signal.SIGINT)
        g.wait(60)
        assert "no drops, no gaps" in g.output()
