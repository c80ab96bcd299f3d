"""How the runtime finds node types: it knows none by name (bus/ never imports nodes/); types come
from the entry-point group `mocap_curves.node_types` (this project's: nodes.NODE_TYPES), or from
a registry the caller hands in; a node process gets its class path in its spec."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from bus.graph import (NODE_TYPES_GROUP, GraphError, load_graph, node_class, node_runtime_spec,
                       registered_node_types)
from bus.relay import Relay
from nodes import NODE_TYPES
from nodes.smoother import Smoother
from tests.test_graph import write

ROOT = Path(__file__).resolve().parents[1]

GRAPH = """\
nodes:
  - id: src
    type: {src}
    params: {{path: walk.csv}}
    outputs: {{effectors: EffectorFrame}}
  - id: tap
    type: relay
    params: {{msg_type: EffectorFrame}}
    inputs: {{in: src/effectors}}
    outputs: {{out: EffectorFrame}}
"""


def test_the_runtime_imports_no_node_module():
    for path in sorted((ROOT / "bus").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            assert not any(n == "nodes" or n.startswith("nodes.") for n in names), f"{path.name} imports {names}"


def test_the_projects_types_come_from_the_entry_point_group():
    registered = registered_node_types()
    missing = {k: v for k, v in NODE_TYPES.items() if registered.get(k) != v}
    assert not missing, (f"not registered in the entry-point group {NODE_TYPES_GROUP} (pyproject.toml "
                         f"[project.entry-points.\"{NODE_TYPES_GROUP}\"]; reinstall: pip install -e .): {missing}")
    assert node_class("smoother") is Smoother


def test_a_registry_handed_in_replaces_the_registered_one(tmp_path):
    path = write(tmp_path, GRAPH.format(src="my_source"))
    with pytest.raises(GraphError, match=r"node 'src': unknown node type 'my_source'"):
        load_graph(path)
    types = {"my_source": "nodes.positions_source:PositionsSource"}
    g = load_graph(path, types=types)
    assert node_runtime_spec(g, "src", str(tmp_path), None)["class"] == "nodes.positions_source:PositionsSource"
    assert node_runtime_spec(g, "tap", str(tmp_path), None)["class"] == "bus.relay:Relay"
    # Handed in, it is the whole registry: the project's own names are not looked up beside it.
    write(tmp_path, GRAPH.format(src="positions_source"))
    with pytest.raises(GraphError, match="unknown node type 'positions_source'"):
        load_graph(path, types=types)
    assert node_class("relay", {}) is Relay and node_class("bus.relay:Relay", {}) is Relay
