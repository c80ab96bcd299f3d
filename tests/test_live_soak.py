"""bench/live.py's soak and its looped takes: a short soak of the live graph on the render walk looped
(capture.loop) holds its memory and restarts no node; the demo's downscaled copy's calibration is
the full-size one scaled (the same points land on the same scaled pixels). No bound on wall-clock
time: the machine is shared."""
from __future__ import annotations

import numpy as np

from motion.capture.multiview import load_camera_group


def test_a_short_soak_holds_its_memory_and_restarts_no_node(shared_data, tmp_path):
    from bench.live import soak, soak_take, soak_verdict

    t = soak_take(shared_data)
    r = soak(tmp_path, t["left"], t["right"], t["calibration"], t["cameras"], seconds=30.0, bin_s=10.0, sample_s=2.0)
    # ended as Ctrl-C ends a take (130), or the graph's own end
    assert r["exit"] in (0, 3, 130), r["log_tail"]
    assert r["received"] > 0 and r["whole"] == r["received"] and not r["bad"], r["log_tail"]
    assert not r["restarts"], r["restarts"]
    # the take went round more than once: the looped stamps went on past its 4 s
    assert max(s for _, s in r["arrivals"]) > 4.0
    v = soak_verdict(r)
    # loose: a looped take's processes grow by far less than this in 30 s (the sink keeps the take it writes)
    assert all(g < 150.0 for g in v["growth_mb"].values()), v["growth_mb"]
    assert "capture" in v["growth_mb"] and "vmc" in v["growth_mb"]


def test_the_downscaled_calibration_projects_as_the_scaled_images(shared_data):
    from bench.live import scaled_group

    group = load_camera_group(shared_data / "render" / "dance" / "calib.yaml", ["cam1", "cam2"])
    w, h = group.cameras[0].size
    small = scaled_group(group, {c.name: (w // 2, h // 2) for c in group.cameras})
    points = np.array([[0.0, 1.0, 0.0], [0.3, 0.2, -0.4], [-0.5, 1.6, 0.2]])
    s = np.array([(w // 2) / w, (h // 2) / h])
    # a pixel centre at integers (OpenCV's): u' = (u + 0.5) s - 0.5
    np.testing.assert_allclose(small.project(points), (group.project(points) + 0.5) * s - 0.5, atol=1e-6)
    assert [c.size for c in small.cameras] == [(w // 2, h // 2)] * 2
