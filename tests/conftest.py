"""Shared test fixtures: where the real recordings are, and a clear skip when they are absent."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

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
