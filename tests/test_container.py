"""Several nodes in one process (a graph's `process:`, bus.container) and a node's `nice:`.

The grouping checked by `--check` (a source in a process, a process of one node, nodes of one process
differing in nice / host / respawn, a path that leaves the process and comes back, a bad nice) and by
`--only` (part of a process refused);
what the supervisor hands each node (its in-process consumers not awaited on the wire, the outside
ones and the recorder still); graphs/positions.yaml on a real clip run composed and uncomposed writing
identical files, every composed node tracing its messages; a composed node that raises on some
messages logged and counted as alone, with the same files as the same graph uncomposed (and a node's
and a process's `nice:` applied: the niceness its process runs at); Ctrl-C in
mid-take flowing through a composed chain to the sink. `--compose` (bus.graph.compose): which
nodes it puts in one process (not the sources, the detectors, a node of another nice or one whose
message would leave and come back), shown by `--check`, and positions.yaml composed so writing the
same files; tools.batch passing it on.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from bus.graph import check_graph, compose, load_graph, node_runtime_spec, parse_graph
from tests.conftest import ROOT

CLIP = "xia_neutral_walk_01"
STAGES = ("outliers", "scaler", "lengths", "spline", "ik", "limits")


def composed(graph: str, tmp: Path, members=STAGES, name: str = "stages", extra=None, nice=None) -> Path:
    """graphs/`graph` with `process: name` (and `nice: nice`) on `members`; `extra`: a node inserted
    after the source."""
    g = yaml.safe_load((ROOT / "graphs" / graph).read_text())
    if extra:
        first = g["nodes"][1]
        extra["inputs"] = dict(first["inputs"])
        key = next(iter(first["inputs"]))
        first["inputs"][key] = f"{extra['id']}/{key}"
        g["nodes"].insert(1, extra)
    for n in g["nodes"]:
        if n["id"] in members:
            if name:
                n["process"] = name
            if nice is not None:
                n["nice"] = nice
    path = tmp / f"{Path(graph).stem}_{name or 'plain'}.yaml"
    path.write_text(yaml.safe_dump(g, sort_keys=False))
    return path


def problems(text: str) -> list[str]:
    g, found = parse_graph(text, "g.yaml")
    return found + check_graph(g)


CHAIN = """
nodes:
  - id: source
    type: positions_source
    params: {path: x.csv}
    {src_extra}
    outputs: {effectors: EffectorFrame}
  - id: outliers
    type: outlier_filter
    {a_extra}
    inputs: {effectors: source/effectors}
    outputs: {effectors: EffectorFrame}
  - id: scaler
    type: scaler
    {b_extra}
    inputs: {effectors: outliers/effectors}
    outputs: {effectors: EffectorFrame}
  - id: lengths
    type: length_check
    {c_extra}
    inputs: {effectors: scaler/effectors}
    outputs: {effectors: EffectorFrame}
"""


def chain(**extra) -> str:
    text = CHAIN
    for k in ("src_extra", "a_extra", "b_extra", "c_extra"):
        text = text.replace("{" + k + "}", extra.get(k, ""))
    return text


def test_a_process_of_stages_passes_the_check():
    assert problems(chain(a_extra="process: stages", b_extra="process: stages", c_extra="process: stages")) == []
    assert problems(chain(a_extra="nice: 10")) == []


@pytest.mark.parametrize("extra, said", [
    ({"src_extra": "process: stages", "a_extra": "process: stages"}, "node 'source' is a source"),
    ({"a_extra": "process: stages", "b_extra": "process: stage"}, "only node 'outliers' is in it"),
    ({"a_extra": "process: stages\n    nice: 5", "b_extra": "process: stages"}, "differ in nice"),
    ({"a_extra": "process: [stages]", "b_extra": "process: stages"}, "process must be a name"),
    ({"a_extra": "nice: -5"}, "nice must be a whole number 0..19"),
    ({"a_extra": "nice: 20"}, "nice must be a whole number 0..19"),
    ({"a_extra": "nice: true"}, "nice must be a whole number 0..19"),
    # outliers and lengths in one process, scaler between them outside: out of the process and back
    ({"a_extra": "process: stages", "c_extra": "process: stages"}, "would leave the process and come back"),
])
def test_the_grouping_is_checked_with_the_file_and_line(extra, said):
    found = problems(chain(**extra))
    hits = [p for p in found if said in p]
    assert hits, found
    assert all(p.startswith("g.yaml:") and p.split(":")[1].isdigit() for p in hits), hits


def test_in_process_consumers_are_handed_over_not_awaited_on_the_wire(tmp_path):
    g = load_graph(composed("positions.yaml", tmp_path))
    spec = node_runtime_spec(g, "lengths", "/tmp/x", None, {"lengths/effectors": {"reliable": 1}})
    out = spec["outputs"]["effectors"]
    # spline is in the process; the sink (flags) and a recorder outside are still awaited on the wire
    assert out["local"] == [["spline", "effectors"]]
    assert out["consumers"]["reliable"] == ["sink"] and out["expect"]["reliable"] == 2
    assert spec["inputs"]["effectors"]["local"] is True and spec["process"] == "stages"
    src = node_runtime_spec(g, "source", "/tmp/x", None)
    assert "local" not in src["outputs"]["effectors"] and src["outputs"]["effectors"]["expect"]["reliable"] == 1
    assert "local" not in node_runtime_spec(g, "outliers", "/tmp/x", None)["inputs"]["effectors"]
    # uncomposed: nothing local, every consumer on the wire
    plain = node_runtime_spec(load_graph(ROOT / "graphs" / "positions.yaml"), "lengths", "/tmp/x", None)
    assert "local" not in plain["outputs"]["effectors"] and plain["outputs"]["effectors"]["expect"]["reliable"] == 2


def launch(graph: Path, source: Path, out: Path, *sets, env=None, timeout=600):
    cmd = [sys.executable, "launch.py", str(graph), "--no-progress", "--set", f"source.path={source}",
           "--set", f"sink.dir={out}"]
    for s in sets:
        cmd += ["--set", s]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          env=env)


def files(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.fixture(scope="module")
def clip(mocap_clips):
    return next(p for p in mocap_clips if p.stem == CLIP)


def test_positions_composed_writes_the_same_files_and_every_node_traces(clip, tmp_path):
    import os

    plain = launch(ROOT / "graphs" / "positions.yaml", clip, tmp_path / "plain")
    assert plain.returncode == 0, plain.stdout + plain.stderr
    env = {**os.environ, "MOCAP_TRACE": str(tmp_path / "trace")}
    comp = launch(composed("positions.yaml", tmp_path), clip, tmp_path / "comp", env=env)
    log = comp.stdout + comp.stderr
    assert comp.returncode == 0, log
    a, b = files(tmp_path / "plain"), files(tmp_path / "comp")
    assert "joints.csv" in a and a.keys() == b.keys()
    assert [k for k in a if a[k] != b[k]] == []
    # each composed node ends its stream itself, its summary line under its own name
    for nid in STAGES:
        assert f"[{nid}] INFO done: in effectors" in log or f"[{nid}] INFO done: in joints" in log, nid
    # the trace: every composed node took and published the clip's two blocks
    for nid in STAGES:
        events = [json.loads(line) for line in (tmp_path / "trace" / f"{nid}.jsonl").read_text().splitlines()]
        assert sum(e[0] == "in" for e in events) == 2 and sum(e[0] == "out" for e in events) >= 2, nid


def test_a_composed_node_that_raises_is_logged_and_counted_as_alone(clip, tmp_path):
    """... and `nice:` applied: flaky alone at nice 7, the process of flaky and the stages at 4."""
    flaky = {"id": "flaky", "type": "tests.slow_flush_node:SlowFlush", "params": {"pass_s": 0.0, "fail_every": 40},
             "outputs": {"effectors": "EffectorFrame"}}
    runs = {}
    for name, members, nice in (("", ("flaky",), 7), ("stages", ("flaky",) + STAGES, 4)):
        g = composed("positions.yaml", tmp_path, members, name, extra=dict(flaky), nice=nice)
        res = launch(g, clip, tmp_path / (name or "plain"), "source.block=1")
        runs[name] = res.stdout + res.stderr
        assert res.returncode == 0, runs[name]
        assert f"[flaky] INFO niceness {nice}" in runs[name], runs[name]
    for log in runs.values():
        # seq 0, 40, ..., 320 of the clip's 327 frames: 9 rejected, named and counted
        assert log.count("[flaky] ERROR input effectors topic source/effectors seq") == 9, log
        assert "errors 9" in log and "flaky: 9 message(s) rejected with an error" in log
        assert "[outliers] INFO done: in effectors (flaky/effectors): received 318" in log, log
    assert files(tmp_path / "plain") == files(tmp_path / "stages")


def test_ctrl_c_mid_take_flows_through_the_composed_chain(clip, tmp_path):
    from bus.harness import GraphProcess

    g = composed("positions.yaml", tmp_path)
    with GraphProcess(g, "--no-progress", "--set", f"source.path={clip}", "--set", f"sink.dir={tmp_path / 'out'}",
                      "--set", "source.block=1", "--set", "source.speed=0.2", home=tmp_path / "home") as run:
        run.wait_announced()
        # the composed stages have taken part of the take (327 frames at 0.2x: ~27 s)
        run.wait_sent("source", "effectors", 30)
        status = run.interrupt(180)
        log = run.output()
    assert status == 130, log
    for nid in STAGES:
        assert f"[{nid}] INFO stopped:" in log or f"[{nid}] INFO done:" in log, (nid, log)
    joints = (tmp_path / "out" / "joints.csv").read_text().splitlines()
    assert 30 <= len(joints) - 1 < 327, len(joints)      # the frames before Ctrl-C, flushed down the chain


def test_only_part_of_a_process_is_refused(tmp_path):
    from bus.supervisor import Supervisor

    g = load_graph(composed("positions.yaml", tmp_path))
    with pytest.raises(ValueError, match="share process 'stages'.*run all of them here or none"):
        Supervisor(g, only=["source", "outliers"])


def test_compose_puts_every_stage_but_the_sources_and_detectors_in_one_process():
    g = load_graph(ROOT / "graphs" / "video.yaml", composed=True)
    assert g.processes() == {"stages": ["triangulate", "outliers", "scaler", "lengths", "spline", "ik", "limits",
                                        "renderer"]}
    assert g.nodes["capture"].process is None and g.nodes["pose_left"].process is None
    assert load_graph(ROOT / "graphs" / "video.yaml").processes() == {}      # the default: a process a node
    g = load_graph(ROOT / "graphs" / "positions.yaml", composed=True)
    assert g.processes() == {"stages": [*STAGES, "sink"]}


def test_compose_leaves_out_a_node_of_its_own_nice_and_what_would_come_back_through_it():
    g, found = parse_graph(chain(c_extra="nice: 5"), "g.yaml")
    assert compose(g) == ["outliers", "scaler"] and check_graph(g) == []
    # scaler niced: lengths is fed through it from outliers (out and back), so it stays out too,
    # and outliers alone makes no process
    g, found = parse_graph(chain(b_extra="nice: 5"), "g.yaml")
    assert compose(g) == [] and g.processes() == {} and check_graph(g) == []
    # a process the graph names is kept as it is
    g, found = parse_graph(chain(a_extra="process: mine", b_extra="process: mine"), "g.yaml")
    assert compose(g) == [] and g.processes() == {"mine": ["outliers", "scaler"]}


def test_launch_compose_check_names_the_process():
    r = subprocess.run([sys.executable, "launch.py", "graphs/video.yaml", "--compose", "--check"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "process stages: triangulate, outliers, scaler, lengths, spline, ik, limits, renderer" in r.stdout
    r = subprocess.run([sys.executable, "launch.py", "graphs/positions.yaml", "--compose", "--replay", "x.mcap",
                        "--only", "spline"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--compose with --replay" in r.stderr


def test_launch_compose_writes_the_same_files(clip, tmp_path):
    from tools.batch import launch_argv

    plain = launch(ROOT / "graphs" / "positions.yaml", clip, tmp_path / "plain")
    assert plain.returncode == 0, plain.stdout + plain.stderr
    argv = launch_argv("launch.py", "graphs/positions.yaml", [f"source.path={clip}", f"sink.dir={tmp_path / 'comp'}"],
                       compose=True)
    assert "--compose" in argv
    comp = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert comp.returncode == 0, comp.stdout + comp.stderr
    a, b = files(tmp_path / "plain"), files(tmp_path / "comp")
    assert "joints.csv" in a and a.keys() == b.keys() and [k for k in a if a[k] != b[k]] == []
    assert "[sink] INFO done" in comp.stdout + comp.stderr
