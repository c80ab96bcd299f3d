"""bench/smoothing.py (issue #27, "Smooth without lag"): its limit stage is graphs/video.yaml's, and
`--no-grid` gives each stage's figures alone (today's, in seconds), never a section written without the grid."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from tests.conftest import ROOT


def test_the_grids_limit_stage_is_the_video_graphs():
    from bench import smoothing

    graph = yaml.safe_load((ROOT / "graphs" / "video.yaml").read_text())
    limits = next(n for n in graph["nodes"] if n["id"] == "limits")["params"]
    assert smoothing.LIMITS == {"hinge_clamp_deg": limits["hinge_clamp_deg"]}


def test_no_grid_is_never_written_into_results():
    from bench import smoothing

    with pytest.raises(SystemExit):
        smoothing.main(["--work", "unused", "--no-grid", "--write"])


def test_the_stages_table_names_each_pairs_worst_point(shared_data):
    """The truth scored as a stage's output: jitter 1.0 at every point, no lag; a point made to shake
    is the pair's worst, by its ratio."""
    from bench import smoothing
    from bench.renders import RENDER
    from bench.truth import FULL_STAGES, load_truth
    from bench.whole_body import POINTS

    truth = load_truth(RENDER / "walk")
    shaken = truth.copy()
    shaken[::2, POINTS.index("LeftKnee"), 1] += 0.01         # 1 cm up every other frame
    same, shook = smoothing.measures(truth, "walk"), smoothing.measures(shaken, "walk")
    assert same["jitter"] == pytest.approx(1.0) and same["lag"] == 0.0
    assert np.nanargmax(shook["ratios"]) == POINTS.index("LeftKnee") and shook["ratios"][POINTS.index("LeftKnee")] > 1.3
    row = {n: same for n, _ in FULL_STAGES} | {"bvh": shook}
    r = {"meta": {"when": "now", "machine": "here"}, "stages": {"walk": {"cam1_cam2": row}, "dance": {}}, "grid": []}
    text = smoothing.format_section(r)
    line = next(x for x in text.splitlines() if x.startswith("| walk | cam1+cam2 |"))
    assert line.endswith(f"| LeftKnee {shook['ratios'][POINTS.index('LeftKnee')]:.2f} |")
    assert "### The grid" not in text
