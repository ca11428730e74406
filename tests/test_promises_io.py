"""Every write is atomic, checked by a write that really fails: the writer runs in a child
process whose file-size limit (RLIMIT_FSIZE, SIGXFSZ ignored) makes the OS refuse the
write part way through, as a full disk would. A previous file at the target must come
through byte for byte and nothing else may be left in the folder. Plus the readers'
refusals the README names (glTF key times out of order).
"""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from usdinbetween.interchange.errors import InputError

TESTS = Path(__file__).resolve().parent
WALK = TESTS.parent / "samples" / "walk_lafan1.bvh"
PREVIOUS = b"the previous output, which a failed write must leave alone\n"

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="needs RLIMIT_FSIZE")

PRELUDE = textwrap.dedent("""
    import resource, signal, sys
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    LIMIT = int(sys.argv[2])
    def arm():
        resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
    path = sys.argv[1]
""")


def failing_write(tmp_path, body: str, name: str, limit: int = 2048):
    """Run ``body`` (which calls ``arm()`` right before writing to ``path``) with a
    previous file at ``path``; check the write failed and left that file as it was."""
    d = tmp_path / "out"
    d.mkdir()
    target = d / name
    target.write_bytes(PREVIOUS)
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    r = subprocess.run([sys.executable, "-c", PRELUDE + textwrap.dedent(body), str(target), str(limit)],
                       capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert r.returncode != 0, "the write was expected to fail:\n" + r.stdout + r.stderr
    assert "arm()" in body
    assert target.read_bytes() == PREVIOUS, f"{name}: the previous file was changed by a failed write"
    assert sorted(p.name for p in d.iterdir()) == [name], "left behind: " + ", ".join(p.name for p in d.iterdir())
    return r


CLIP = f"""
from usdinbetween.interchange.bvh import read_bvh
clip = read_bvh({str(WALK)!r}).slice(0, 60)
"""


def test_bvh_write_is_atomic(tmp_path):
    failing_write(tmp_path, CLIP + """
from usdinbetween.interchange.bvh import write_bvh
arm()
write_bvh(clip, path)
""", "take.bvh")


@pytest.mark.parametrize("ext", [".usda", ".usdc", ".gltf", ".glb"])
def test_clip_writers_are_atomic(tmp_path, ext):
    pytest.importorskip("pxr") if ext.startswith(".usd") else pytest.importorskip("pygltflib")
    failing_write(tmp_path, CLIP + """
from usdinbetween.interchange import formats
arm()
formats.write_clip(clip, path)
""", "take" + ext)


@pytest.mark.parametrize("ext", [".bvh", ".usda", ".glb"])
def test_writers_leave_a_read_only_file_alone(tmp_path, ext):
    """The Python API, as the command line: an existing read-only file is not replaced by the
    atomic rename (it was, the folder being writable)."""
    pytest.importorskip("pxr") if ext.startswith(".usd") else None
    from usdinbetween.interchange import formats
    from usdinbetween.interchange.bvh import read_bvh
    clip = read_bvh(str(TESTS.parent / "samples" / "walk_lafan1.bvh"))
    out = tmp_path / ("take" + ext)
    out.write_bytes(b"locked")
    out.chmod(0o444)
    with pytest.raises(InputError, match="take.*: the output exists and is read-only"):
        formats.write_clip(clip, out)
    from usdinbetween.interchange import fileio                  # every other output (JSON, PNG) too
    with pytest.raises(InputError, match="read-only"):
        with fileio.atomic_open(out, "w") as f:
            f.write("replaced")
    assert out.read_bytes() == b"locked" and [p.name for p in tmp_path.iterdir()] == [out.name]


def test_cli_fill_output_is_atomic(tmp_path):
    """The command line, the model loaded, the output failing to be written."""
    (tmp_path / "in").mkdir()
    src = tmp_path / "in" / "stage.usda"
    src.write_bytes((TESTS.parent / "samples" / "stage.usda").read_bytes())
    r = failing_write(tmp_path, f"""
from usdinbetween.interchange import formats
from usdinbetween.runtime import cli
orig = formats.write_clip
def write(*a, **k):
    arm()
    return orig(*a, **k)
formats.write_clip = write
sys.exit(cli.main([{str(src)!r}, "-o", path]))
""", "stage.inbetween.usda")
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr


def test_preview_png_is_atomic(tmp_path):
    pytest.importorskip("matplotlib")
    failing_write(tmp_path, CLIP + """
from usdinbetween.runtime.preview import preview
arm()
preview(clip, path, frames=4)
""", "strip.png")


def test_checkpoint_save_is_atomic(tmp_path):
    pytest.importorskip("torch")
    failing_write(tmp_path, """
import torch
from pathlib import Path
from usdinbetween.train import loop
state = {"generator": {"w": torch.arange(100000, dtype=torch.float32)}, "it": 7}
arm()
loop.save_checkpoint(Path(path), state)
""", "checkpoint.pt")


def test_bench_json_is_atomic(tmp_path):
    """The benchmark's results JSON (the write armed when json.dump starts)."""
    pytest.importorskip("torch")
    from usdinbetween.interchange.bvh import read_bvh, write_bvh
    data = tmp_path / "data"
    (data / "dataset-1").mkdir(parents=True)
    walk = read_bvh(WALK)
    write_bvh(walk.slice(0, 200), data / "dataset-1" / "dataset-1_walk_normal_001.bvh")
    write_bvh(walk.slice(200, 400), data / "dataset-1" / "dataset-1_walk_active_001.bvh")
    failing_write(tmp_path, f"""
import json
from usdinbetween.train import bench
orig = json.dump
def dump(*a, **k):
    arm()
    return orig(*a, **k)
json.dump = dump
sys.exit(bench.main(["--data", {str(data)!r}, "--split", "bandai", "--out", path, "--cache", {str(tmp_path / 'cache')!r},
                     "--no-progress"]))
""", "results.json", limit=256)


# ------------------------------------------------------------------ readers

def test_gltf_key_times_out_of_order_refused(tmp_path):
    pygltflib = pytest.importorskip("pygltflib")
    from usdinbetween.interchange import formats
    from usdinbetween.interchange.bvh import read_bvh
    ok = tmp_path / "ok.glb"
    formats.write_clip(read_bvh(WALK).slice(0, 20), ok)
    g = pygltflib.GLTF2().load(str(ok))
    blob = bytearray(g.binary_blob())
    acc = g.accessors[g.animations[0].samplers[0].input]
    view = g.bufferViews[acc.bufferView]
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    times = np.frombuffer(bytes(blob[start:start + 4 * acc.count]), np.float32).copy()
    assert (np.diff(times) > 0).all()
    for name, t in (("swapped", [0, 2, 1]), ("repeated", [0, 1, 1])):
        bad_t = times.copy()
        bad_t[3:6] = times[3:6][t]
        blob[start:start + 4 * acc.count] = bad_t.tobytes()
        g.set_binary_blob(bytes(blob))
        bad = tmp_path / f"{name}.glb"
        g.save_binary(str(bad))
        with pytest.raises(InputError, match="increasing"):
            formats.read_clip(bad)
