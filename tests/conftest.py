"""Shared test fixtures: where the real recordings are, and a clear skip when they are absent."""
from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

# Node processes run BLAS single-threaded (bus.supervisor); so does the test process, before numpy
# loads, so a stage computed here and in a node process rounds the same way.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# ../shared/data beside the project's root (CI has it; a user's fresh clone may not).
SHARED_DATA = Path(os.environ.get("MOCAP_SHARED_DATA", ROOT.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real recordings not found at {SHARED_DATA} (needs ../shared/data beside the project)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def mocap_clips(shared_data) -> list[Path]:
    clips = sorted((shared_data / "mocap").glob("*.bvh"))
    if not clips:
        pytest.skip(f"no BVH clips in {shared_data / 'mocap'}")
    return clips


@functools.cache
def clip_tracks(path: Path):
    """A BVH clip's five effector tracks (motion.formats.bvh.clip_effector_tracks), parsed once per test
    session for every module that uses it. Shared: copy before changing its arrays."""
    from motion.formats.bvh import clip_effector_tracks, parse_bvh

    return clip_effector_tracks(parse_bvh(path.read_text(), str(path)), str(path))


def noisy_clip(path: Path, seed: int, work: Path) -> dict:
    """A real clip, its actor-fitted character (YAML in `work`) and a corrupted copy as a positions
    CSV (`work`/noisy.csv): what the pipeline tests feed the graph and its nodes."""
    import numpy as np
    import yaml

    from motion.formats.bvh import clip_effector_tracks, fit_character_to_actor, parse_bvh
    from motion.curves.noise import corrupt_tracks
    from motion.formats.tables import format_positions_csv

    tracks = clip_effector_tracks(parse_bvh(path.read_text(), str(path)), str(path))
    character = fit_character_to_actor(tracks)
    ch_path = work / "character.yaml"
    ch_path.write_text(yaml.safe_dump(character.to_dict()))
    noisy, valid, truth = corrupt_tracks(tracks.times, tracks.positions, seed=seed)
    csv_path = work / "noisy.csv"
    csv_path.write_text(format_positions_csv(tracks.times, np.where(valid[..., None], noisy, np.nan)))
    return {"bvh": path, "tracks": tracks, "character": character, "character_path": ch_path, "csv": csv_path,
            "noisy": noisy, "valid": valid, "truth": truth, "work": work}


def free_base_port(count: int) -> int:
    """A port with `count` free ports from it on loopback (tcp graphs' base_port, a Dask scheduler),
    below the kernel's ephemeral range: a port inside it can be taken between this check and the
    bind by any outgoing connection on the machine (CI failed once on exactly that)."""
    import socket
    import time

    from bus.graph import ephemeral_port_range

    low = ephemeral_port_range()[0]
    top = min(low, 32768) - count
    for base in range(20000 + (time.monotonic_ns() // 1000) % (top - 20000) // 10 * 10, top, 10):
        socks = []
        try:
            for p in range(base, base + count):
                s = socket.socket()
                s.bind(("127.0.0.1", p))
                socks.append(s)
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free ports on loopback")


def stepping_feet(n=240, rate=60.0, ankle=0.1):
    """Made-up steps for the contact and planting tests. A walk of steps along +Z, feet 0.2 m apart: each foot planted 0.6 s, then 0.4 s in the air
    (a 0.25 m high arc, forward 0.8 m), the feet in turn; (times, feet (N, 2, 3), planted (N, 2))."""
    import numpy as np

    t = np.arange(n) / rate
    feet = np.zeros((n, 2, 3))
    planted = np.zeros((n, 2), bool)
    for f in range(2):
        phase = (t + 0.5 * f) % 1.0
        step = np.floor(t + 0.5 * f)
        swing = phase >= 0.6
        s = np.clip((phase - 0.6) / 0.4, 0, 1)
        feet[:, f, 0] = 0.1 if f == 0 else -0.1
        feet[:, f, 1] = ankle + np.where(swing, 0.25 * np.sin(np.pi * s), 0.0)
        feet[:, f, 2] = 0.8 * (step + np.where(swing, s, 0.0))
        planted[:, f] = ~swing
    return t, feet, planted
