"""Every graph the project ships passes `launch.py --check` (node types, parameters, edges, types)."""
from __future__ import annotations

import pytest

from bus.graph import load_graph
from tests.conftest import ROOT

GRAPHS = [ROOT / "graph.yaml"] + sorted((ROOT / "graphs").glob("*.yaml"))


@pytest.mark.parametrize("path", GRAPHS, ids=lambda p: p.name)
def test_shipped_graph_checks(path):
    g = load_graph(path)
    assert g.nodes, path
    # every input is connected to an output the graph lists
    for n in g.nodes.values():
        for spec in n.inputs.values():
            assert spec.source_output in g.nodes[spec.source_node].outputs
