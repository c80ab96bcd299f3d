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


def test_the_live_length_stage_judges_the_hips_by_the_facing_as_offline():
    """The live graph's length stage judges a hip width by the facing from the nose and ears, as the
    offline graph's: without it a fifth of the walk's live frames lost their hips and, past the live
    IK's hold, their pose (bench/RESULTS.md "Live: the live stages against offline (issue #28)")."""
    live = load_graph(ROOT / "graphs" / "live_pose.yaml").nodes["lengths"]
    offline = load_graph(ROOT / "graphs" / "video.yaml").nodes["lengths"]
    assert live.type == offline.type == "length_check"
    for k in ("facing_widths", "facing_width_deg", "bone_tolerance"):
        assert live.params.get(k) == offline.params.get(k), k
    assert live.params.get("facing_widths") is True
