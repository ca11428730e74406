"""A short, seeded fuzz campaign (fuzz/): every outcome must be good (exit 0, or exit 2
with one line naming the file; inputs untouched, nothing left behind, keys kept). The long
mode is ``python -m fuzz --minutes 60`` (README, "Limits")."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fuzz import mutators, runner  # noqa: E402


def test_mutators_are_deterministic():
    import random
    data = (ROOT / "tests/fixtures/hostile/bvh/walk.bvh").read_bytes()
    a = mutators.mutate(random.Random("s:1"), "walk.bvh", data)
    b = mutators.mutate(random.Random("s:1"), "walk.bvh", data)
    assert a == b


@pytest.mark.slow
def test_short_seeded_campaign(tmp_path):
    counts, bad, stats = runner.campaign(n_per_family=8, seed=7, work=tmp_path / "work")
    summary = {f: {k: v for k, v in c.items() if v} for f, c in counts.items()}
    assert not bad, [(r["outcome"], r["what"], r["argv"], str(r.get("detail"))[-400:]) for r in bad]
    for fam, st in stats.items():
        assert st["cases"] >= 8, summary
        assert st["max_peak_mb"] < 2048, stats
    assert sum(c["ok"] for c in counts.values()) > 0, summary  # the good path is exercised too
