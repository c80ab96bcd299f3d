"""Shared test fixtures: where the real recordings are, and a clear skip when they are absent."""
from __future__ import annotations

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
