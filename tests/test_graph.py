"""Graph files: loading with line numbers, `launch.py --check`, and what nodes are told at start."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import launch
from bus.graph import GraphError, load_graph, node_class, node_runtime_spec
from motion.formats.tables import format_positions_csv

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def csv_path(tmp_path) -> Path:
    t = np.arange(30) / 60.0
    pos = np.random.default_rng(1).normal(size=(30, 5, 3))
    p = tmp_path / "walk.csv"
    p.write_text(format_positions_csv(t, pos))
    return p


def write(tmp_path, text: str) -> Path:
    p = tmp_path / "g.yaml"
    p.write_text(text)
    return p


GOOD = """\
name: chain
nodes:
  - id: src
    type: positions_source
    params: {{path: {csv}, block: 1}}
    outputs: {{effectors: EffectorFrame}}
  - id: smooth
    type: smoother
    params: {{method: none}}
    inputs: {{effectors: src/effectors}}
    outputs: {{effectors: EffectorFrame}}
  - id: tap
    type: relay
    params: {{msg_type: EffectorFrame}}
    inputs:
      in: {{source: smooth/effectors, mode: latest, queue: 3}}
    outputs: {{out: EffectorFrame}}
"""


def check(path, capsys) -> tuple[int, str]:
    status = launch.main([str(path), "--check"])
    cap = capsys.readouterr()
    return status, cap.out + cap.err


def test_a_good_graph_passes(tmp_path, csv_path, capsys):
    status, out = check(write(tmp_path, GOOD.format(csv=csv_path)), capsys)
    assert status == 0, out
    assert "OK (3 nodes, 2 edges, transport ipc)" in out


def test_unknown_node_type_names_file_and_line(tmp_path, csv_path, capsys):
    text = GOOD.format(csv=csv_path).replace("type: smoother", "type: smoothr")
    path = write(tmp_path, text)
    status, out = check(path, capsys)
    assert status == 2
    assert f"{path}:8: node 'smooth': unknown node type 'smoothr'" in out
    assert "smoother" in out  # the known types are listed


def test_unloadable_node_type_is_a_problem_not_a_crash(tmp_path, csv_path, capsys):
    path = write(tmp_path, GOOD.format(csv=csv_path).replace("type: relay", "type: no_such_module:Node"))
    status, out = check(path, capsys)
    assert status == 2
    assert f"{path}:13: node 'tap': node type 'no_such_module:Node' cannot be loaded: ModuleNotFoundError" in out


def test_unknown_and_mistyped_parameters_name_their_line(tmp_path, csv_path, capsys):
    text = GOOD.format(csv=csv_path).replace("params: {method: none}", "params:\n      method: none\n      cutof_hz: 3")
    text = text.replace("block: 1}", "block: one}")
    path = write(tmp_path, text)
    status, out = check(path, capsys)
    assert status == 2
    assert f"{path}:11: node 'smooth': unknown parameter(s) ['cutof_hz']" in out
    assert f"{path}:5: node 'src': parameter block: expected an integer, got 'one'" in out


def test_dangling_inputs_name_the_edge(tmp_path, csv_path, capsys):
    text = GOOD.format(csv=csv_path).replace("effectors: src/effectors", "effectors: source/effectors")
    text = text.replace("source: smooth/effectors", "source: smooth/positions")
    path = write(tmp_path, text)
    status, out = check(path, capsys)
    assert status == 2
    assert f"{path}:10: edge source/effectors -> smooth.effectors: dangling input, no node 'source'" in out
    assert (f"{path}:16: edge smooth/positions -> tap.in: dangling input, node 'smooth' lists no output "
            f"'positions'") in out


def test_type_mismatch_across_an_edge(tmp_path, csv_path, capsys):
    text = GOOD.format(csv=csv_path).replace("params: {msg_type: EffectorFrame}", "params: {msg_type: JointFrame}")
    text = text.replace("outputs: {out: EffectorFrame}", "outputs: {out: JointFrame}")
    path = write(tmp_path, text)
    status, out = check(path, capsys)
    assert status == 2
    assert (f"{path}:16: edge smooth/effectors -> tap.in: type mismatch, smooth/effectors publishes EffectorFrame "
            f"but tap.in takes JointFrame") in out


def test_cycle_names_its_nodes_and_edge(tmp_path, csv_path, capsys):
    text = GOOD.format(csv=csv_path) + """\
  - id: back
    type: smoother
    inputs: {effectors: loop/effectors}
    outputs: {effectors: EffectorFrame}
  - id: loop
    type: smoother
    inputs: {effectors: back/effectors}
    outputs: {effectors: EffectorFrame}
"""
    path = write(tmp_path, text)
    status, out = check(path, capsys)
    assert status == 2
    assert f"{path}:24: cycle back <- loop <- back (edge back/effectors -> loop.effectors)" in out


def test_structural_problems_are_all_reported_at_once(tmp_path, capsys):
    path = write(tmp_path, """\
nodes:
  - id: a
    type: positions_source
    outputs: {effectors: EffectorFrame}
    colour: red
  - id: a
    type: smoother
    inputs: {effectors: {source: a/effectors, mode: fastest}}
  - id: 9bad
    type: smoother
  - id: c
    type: smoother
    inputs: {effectors: {source: a/effectors, max_lag_s: -1}}
nodez: []
""")
    status, out = check(path, capsys)
    assert status == 2
    assert f"{path}:14: unknown top-level key 'nodez'" in out
    assert f"{path}:13: node 'c' input 'effectors': max_lag_s must be a positive number of seconds, got -1" in out
    assert f"{path}:5: node 'a': unknown key 'colour'" in out
    assert f"{path}:6: duplicate node id 'a' (first at line 2)" in out
    assert f"{path}:9: node 2: 'id' must be a name" in out


def test_invalid_yaml_names_its_line(tmp_path, capsys):
    path = write(tmp_path, "nodes:\n  - id: a\n    type: [unclosed\n")
    status, out = check(path, capsys)
    assert status == 2
    assert f"{path}:4: not valid YAML" in out or f"{path}:3: not valid YAML" in out


def test_overrides_are_checked_like_the_file(tmp_path, csv_path):
    path = write(tmp_path, GOOD.format(csv=csv_path))
    g = load_graph(path, ["smooth.method=butterworth"])
    assert g.nodes["smooth"].params["method"] == "butterworth"
    with pytest.raises(GraphError, match="is not one of"):
        load_graph(path, ["smooth.method=fancy"])
    with pytest.raises(GraphError, match="no node 'nope'"):
        load_graph(path, ["nope.x=1"])


def test_check_from_the_command_line(tmp_path, csv_path):
    path = write(tmp_path, GOOD.format(csv=csv_path).replace("src/effectors", "src/effector"))
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(path), "--check"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2
    assert f"{path}:10: edge src/effector -> smooth.effectors: dangling input" in r.stderr


def test_nodes_wait_only_for_the_consumers_that_are_started(tmp_path, csv_path):
    g = load_graph(write(tmp_path, GOOD.format(csv=csv_path)))
    full = node_runtime_spec(g, "smooth", "/tmp/x", None)
    assert full["outputs"]["effectors"]["expect"] == {"reliable": 0, "latest": 1}
    part = node_runtime_spec(g, "smooth", "/tmp/x", None, {"smooth/effectors": {"reliable": 1}}, running={"smooth"})
    assert part["outputs"]["effectors"]["expect"] == {"reliable": 1, "latest": 0}
    assert full["inputs"]["effectors"]["endpoint"] == "ipc:///tmp/x/src.r"
    tap = node_runtime_spec(g, "tap", "/tmp/x", None)
    assert tap["inputs"]["in"] == {"topic": "smooth/effectors", "endpoint": "ipc:///tmp/x/smooth.l",
                                   "mode": "latest", "queue": 3}


def test_tcp_graphs_get_loopback_ports_and_keys(tmp_path, csv_path):
    g = load_graph(write(tmp_path, "transport: tcp\nbase_port: 30100\n" + GOOD.format(csv=csv_path)))
    spec = node_runtime_spec(g, "smooth", "/tmp/x", None)
    assert spec["endpoints"]["bind_reliable"] == "tcp://127.0.0.1:30102"
    assert spec["inputs"]["effectors"]["endpoint"] == "tcp://127.0.0.1:30100"
    assert spec["keys"] == str(tmp_path / ".keys")


def test_node_types_by_module_path():
    from bus.relay import Relay

    assert node_class("relay") is Relay
    assert node_class("bus.relay:Relay") is Relay
    with pytest.raises(KeyError, match="unknown node type"):
        node_class("bus.relay")
