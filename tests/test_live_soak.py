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


def test_the_soak_bins_and_the_clock_recovered_from_vmc_s_lines():
    from bench.live import clock_from_log, soak_bins, soak_verdict

    # 30 poses/s for 3 minutes, the latency 200 ms in the first minute and 300 ms after; vmc's
    # once-a-second lines say the window's p50, as nodes.common.LiveMeter logs them
    origin, start = 1000.0, 995.0
    stamps = np.arange(0, 180, 1 / 30)
    latency = np.where(stamps < 60, 0.2, 0.3)
    arrivals = np.stack([origin + stamps + latency, stamps], axis=1)
    log = [[t + 0.05 - start, f"[vmc] INFO live: 30.0 poses sent/s, glass-to-pose p50 {1000 * (0.2 if t < origin + 60.2 else 0.3):.0f} ms, "
                               "p95 1 ms (last 1.0 s); 0 frame(s) without a pose so far"]
           for t in np.arange(origin + 1.3, origin + 180, 1.0)]
    r = {"arrivals": arrivals.tolist(), "log": log, "start": start, "first": float(arrivals[0, 0]), "seconds": 180.0,
         "bin_s": 60.0, "clock": None, "restarts": [],
         "samples": [[float(arrivals[0, 0]) + t, {"vmc": 80.0 + t / 60, "sink": 80.0 + t / 6}] for t in range(0, 181, 5)]}
    got = clock_from_log(r)
    assert got is not None and abs(got[0] - origin) < 0.005 and got[2] > 100
    bins = r["bins"] = soak_bins(r)
    # 1800 a minute (the latency's step moves 3 poses' arrivals into the next minute, the last out of the end)
    assert 5394 <= sum(b["poses"] for b in bins) <= 5400 and all(abs(b["poses"] - 1800) <= 3 for b in bins)
    np.testing.assert_allclose([b["p50_ms"] for b in bins], [200, 300, 300], atol=6)
    v = soak_verdict(r)
    assert not v["p50"][0] and v["rate"][0] and not v["restarts"]
    assert abs(v["growth_mb"]["sink"] - 20.0) < 1.5 and abs(v["growth_mb"]["vmc"] - 2.0) < 0.2
    r["clock"] = {"origin": origin, "speed": 1.0}
    np.testing.assert_allclose([b["p50_ms"] for b in soak_bins(r)], [200, 300, 300], atol=1e-6)
