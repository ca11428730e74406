"""Where the shared data lives: ``../shared/data`` beside the checkout (CI has it, a
user's clone does not: tests that need it skip with a reason)."""
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
BANDAI = SHARED / "bandai-namco"


def bandai_bvh(tmp_path, name="dataset-1/dataset-1_walk_normal_001.bvh"):
    """Extract one Bandai BVH from its archive into tmp_path, or skip."""
    import tarfile
    arch = BANDAI / "dataset-1.tar.xz"
    if not arch.exists():
        pytest.skip(f"Bandai Namco data not found at {BANDAI} (the shared data folder beside the checkout)")
    with tarfile.open(arch) as tf:
        m = tf.getmember(name)
        data = tf.extractfile(m).read()
    out = tmp_path / Path(name).name
    out.write_bytes(data)
    return out
