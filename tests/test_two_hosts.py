"""A live graph across two hosts on the bus (ZeroMQ tcp with CURVE), on loopback with two launches:
the "camera host" runs capture and the two pose detectors (`--only`), the second launch the rest,
as the README's "A live graph on two hosts" says. The demo's videos stand in for the cameras."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import yaml

from tests.conftest import ROOT, free_base_port

CAMERA_HOST = ("capture", "pose_left", "pose_right")
# the graph file's nodes of the camera host: the capture and its detectors (one per camera, `each:`)
CAMERA_HOST_NODES = ("capture", "pose_{camera}")


def two_host_graph(tmp_path, base_port: int):
    """graphs/live_pose.yaml on tcp with CURVE keys; every input reliable (the detectors and the
    renderer take every frame), so that the counts are exact and not the machine's speed."""
    g = yaml.safe_load((ROOT / "graphs" / "live_pose.yaml").read_text())
    g.update(transport="tcp", keys="keys", base_port=base_port)
    for n in g["nodes"]:
        if n["id"] in CAMERA_HOST_NODES:
            n["host"] = "127.0.0.1"         # the camera host's address (its publishers bind there)
        for name, spec in (n.get("inputs") or {}).items():
            if isinstance(spec, dict):
                n["inputs"][name] = spec["source"]
    path = tmp_path / "two_hosts.yaml"
    path.write_text(yaml.safe_dump(g, sort_keys=False))
    return path, [n["id"] for n in g["nodes"] if n["id"] not in CAMERA_HOST_NODES]


def test_a_live_graph_spans_two_launches_over_tcp_with_curve(shared_data, tmp_path):
    from tests.demo_data import demo_cameras, demo_video

    calib = tmp_path / "calib.yaml"
    demo_cameras(shared_data).stereo("cam01", "cam02").save(calib)
    graph, rest = two_host_graph(tmp_path, free_base_port(40))
    out = tmp_path / "out"
    launch = [sys.executable, str(ROOT / "launch.py"), str(graph), "--no-progress"]
    second = subprocess.Popen(launch + ["--only", ",".join(rest), "--set", f"triangulate.calibration={calib}",
                                        "--set", "scaler.warmup_s=1.0", "--set", f"renderer.out_dir={out}",
                                        "--set", "renderer.video=false"],
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    camera = subprocess.Popen(launch + ["--only", ",".join(CAMERA_HOST), "--set", "capture.source=video",
                                        "--set", f"capture.left={demo_video(shared_data, 'cam01')}",
                                        "--set", f"capture.right={demo_video(shared_data, 'cam02')}",
                                        "--set", "capture.speed=0"],
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        camera_log, _ = camera.communicate(timeout=400)
        second_log, _ = second.communicate(timeout=120)
    finally:
        for p in (camera, second):
            if p.poll() is None:
                p.kill()
                p.wait()
    assert camera.returncode == 0, camera_log[-3000:]
    assert second.returncode == 0, second_log[-3000:]
    # the camera host's publishers waited for the other launch's subscribers: nothing lost on the way
    assert "going live without every subscriber" not in camera_log
    assert "no drops, no gaps" in second_log, second_log[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["missing_by_effector"]["Head"]["frames"] == 100       # every frame of the demo crossed
    assert summary["frames_out"] > 0
    assert (tmp_path / "keys" / "public").is_dir()                       # CURVE: one key set, shared


def test_the_camera_hosts_publishers_await_the_other_launchs_subscribers(tmp_path):
    """tcp: a publisher started with `--only` waits for the graph's consumers launched elsewhere;
    ipc: only for those started with it (nobody else can reach its endpoints)."""
    from bus.graph import load_graph
    from bus.supervisor import Supervisor

    graph, _ = two_host_graph(tmp_path, 30000)
    sup = Supervisor(load_graph(str(graph)), only=list(CAMERA_HOST), progress=False)
    shutil.rmtree(sup.run_dir)
    assert sup.children["pose_left"].spec["outputs"]["keypoints"]["expect"] == {"reliable": 1, "latest": 0}
    # the renderer and the live view (two_host_graph makes every input reliable)
    assert sup.children["capture"].spec["outputs"]["preview"]["expect"] == {"reliable": 2, "latest": 0}
    ipc = load_graph(str(ROOT / "graphs" / "live_pose.yaml"))
    sup = Supervisor(ipc, only=list(CAMERA_HOST), progress=False)
    shutil.rmtree(sup.run_dir)
    assert sup.children["pose_left"].spec["outputs"]["keypoints"]["expect"] == {"reliable": 0, "latest": 0}
