"""Hostile inputs (issue 12): each case the issue lists, as a small fixture in
tests/fixtures/hostile/, run through the command line in process. The promise checked
every time: exit 2 with ONE line on stderr naming the user's file (or exit 0 where the
input is fine), inputs untouched, no file left behind."""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tracemalloc
from pathlib import Path

import pytest

from usdinbetween.interchange import fileio, limits
from usdinbetween.interchange.errors import InputError
from usdinbetween.runtime.cli import main

HOSTILE = Path(__file__).parent / "fixtures" / "hostile"


def _digest(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.rglob("*") if p.is_file()}


@pytest.fixture
def run(tmp_path, capfd):
    """Copy fixture files into a fresh folder and run the CLI there: (rc, stdout, stderr lines)."""
    def go(files, argv_fn, expect_rc=None):
        for f in files:
            src = HOSTILE / f
            dst = tmp_path / src.relative_to(HOSTILE)
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(src, dst)
        before = _digest(tmp_path)
        capfd.readouterr()
        rc = main([str(a) for a in argv_fn(tmp_path)])
        out, err = capfd.readouterr()
        lines = [ln for ln in err.splitlines() if ln.strip()]
        after = _digest(tmp_path)
        assert {k: v for k, v in after.items() if k in before} == before, "an input was modified"
        if rc != 0:
            assert set(after) == set(before), f"files left behind: {set(after) - set(before)}"
        if expect_rc is not None:
            assert rc == expect_rc, (rc, out, err)
        return rc, out, lines
    return go


@contextlib.contextmanager
def _peak_mb():
    """The peak of traced allocations (MB) inside the block, as a callable read after it. A
    memory measure, not a timing one: it does not depend on how loaded the machine is."""
    tracemalloc.start()
    box = []
    try:
        yield lambda: box[0]
    finally:
        box.append(tracemalloc.get_traced_memory()[1] / 2 ** 20)
        tracemalloc.stop()


def refused(run, files, argv_fn, *words, name=None):
    rc, _, lines = run(files, argv_fn, 2)
    assert len(lines) == 1, lines
    assert lines[0].startswith("usdinbetween: error: ")
    name = name or Path(files[0]).name
    assert name in lines[0], lines
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


# --------------------------------------------------------------------- 1. data loss

def test_output_may_not_be_a_sublayer_of_the_input(run):
    files = ["usd/top.usda", "usd/walk.usda"]
    line = refused(run, files, lambda d: [d / "usd/top.usda", "-o", d / "usd/walk.usda"], "reads")
    assert "walk.usda" in line
    refused(run, files, lambda d: ["convert", d / "usd/top.usda", d / "usd/walk.usda"])


def test_output_may_not_be_the_input_itself(run):
    refused(run, ["bvh/walk.bvh"], lambda d: ["convert", d / "bvh/walk.bvh", d / "bvh/walk.bvh"], "input")


def test_nul_byte_in_a_sublayer_path_is_one_line(run):
    # found by the long fuzz run: a NUL byte in an asset path broke the output check
    refused(run, ["usd/nul_sublayer.usda"], lambda d: ["convert", d / "usd/nul_sublayer.usda", d / "out.bvh"])
    # ... and the sandbox check (the second long fuzz run)
    refused(run, ["usd/nul_sublayer.usda"], lambda d: ["--sandbox", d / "usd/nul_sublayer.usda", "-o", d / "out.usd"])


def test_damaged_usdc_is_one_line_before_usd_reads_it(run):
    # found by the 10,000-case fuzz runs: a bit flip in a .usdc's TOKENS section made USD
    # hand Python a joint token of invalid UTF-8 (UnicodeDecodeError); another made the table
    # of contents claim 57 million sections, and USD allocated 1.8 GB for a 25 KB file
    # ... and the same inside a .usdz whose zip CRC no longer matches (USD does not check it)
    for f in ("usd/nonutf8_joint.usdc", "usd/toc_sections.usdc", "usd/toc_sections.usdz"):
        refused(run, [f], lambda d: [d / f, "-o", d / "out.bvh"], "damaged USD binary")
        refused(run, [f], lambda d: ["info", d / f], "damaged USD binary")
        refused(run, [f], lambda d: ["convert", d / f, d / "out.glb"], "damaged USD binary")


def test_a_non_utf8_name_from_usd_is_one_line():
    # what USD hands over as it is: a reader raising UnicodeDecodeError (a name whose bytes
    # are not UTF-8) ends as one InputError naming the file
    from usdinbetween.interchange import usd

    @usd._utf8_refused
    def reader(path):
        return b"joint_\xe7".decode("utf-8")

    with pytest.raises(InputError, match=r"^rig\.usdc: a name or string in the file is not valid UTF-8 \(byte 0xe7\)"):
        reader("rig.usdc")


def test_huge_glTF_node_translation_is_refused_not_written(run):
    # found by the 10,000-case fuzz run: a node translation of 1.1e12 m was accepted and
    # written to a BVH no reader takes (every reader's result is now checked in cm)
    f = "gltf/huge_translation.glb"
    refused(run, [f], lambda d: [d / f, "-o", d / "out.bvh"], "hand_r", "beyond")


def test_input_files_lists_every_layer():
    files = {p.name for p in fileio.input_files(HOSTILE / "usd/top.usda")}
    assert {"top.usda", "walk.usda"} <= files


# --------------------------------------------------------------------- 2. bombs

@pytest.mark.parametrize("files, words", [
    (["bvh/frame_time_1e6.bvh"], ["fps"]),
    (["gltf/last_key_1e5.gltf"], ["limit"]),
    (["gltf/key_3e38.gltf"], ["limit"]),
    (["usd/end_2e6.usda"], ["limit"]),
    (["usd/tcps_tiny.usda"], ["fps"]),
    (["usd/tcps_sublayer.usda", "usd/walk.usda"], ["timeCodesPerSecond"]),
])
def test_memory_and_time_bombs_are_refused_at_once(run, files, words):
    """Refused before the frames are made: the refusal's peak of traced allocations (numpy's
    included) stays small, where obeying the file would take gigabytes."""
    with _peak_mb() as peak:
        refused(run, files, lambda d: ["convert", d / files[0], d / "out.bvh"], *words)
    assert peak() < 64, f"{peak():.0f} MB allocated before the refusal"


def test_an_absurd_fps_in_this_tools_glTF_note_is_set_aside_not_obeyed(run):
    """The extras' 1e9 fps would be a frame bomb if obeyed; it was refused, and with it a
    file whose key times are fine. The note is set aside (one warning) and the key times
    give the clip: 9 frames at 30 fps, read at once."""
    f = "gltf/fps_1e9.gltf"
    rc, out, lines = run([f], lambda d: ["convert", d / f, d / "out.bvh"], 0)
    assert len(lines) == 1 and lines[0].startswith("usdinbetween: warning: ") and "fps_1e9.gltf" in lines[0]
    assert "extras say 1e+09 fps, outside 0.1 to 1000 fps: the extras are ignored" in lines[0]
    assert "9 frames on LaFAN1" in out


def test_limits_are_declared_in_one_table():
    names = [n for n, _ in limits.TABLE]
    assert "frames per clip" in names and "hierarchy depth" in names and "input file size" in names
    with pytest.raises(InputError, match="limit"):
        limits.check_frames("x", limits.MAX_FRAMES + 1)
    with pytest.raises(InputError, match="joint samples"):
        limits.check_frames("x", limits.MAX_FRAMES, 1000)


# --------------------------------------------------------------------- 3. silent corruption

@pytest.mark.parametrize("name", ["bvh/channels_zzx.bvh", "bvh/channels_xxx.bvh"])
def test_degenerate_channel_orders_are_refused(run, name):
    refused(run, [name], lambda d: [d / name, "--keys", "4", "-o", d / "out.bvh"], "rotation axis")


# --------------------------------------------------------------------- 4. tracebacks

def test_prefixed_lafan1_rig_with_an_extra_joint_is_mapped(run):
    rc, out, _ = run(["bvh/prefixed_extra_joint.bvh"], lambda d: ["info", d / "bvh/prefixed_extra_joint.bvh"], 0)
    assert "rig:LeftHandIndex1" in out


@pytest.mark.parametrize("name, words", [
    ("usd/non_utf8.usda", []),
    ("usd/corrupt.usdc", []),
    ("usd/corrupt.usdz", []),
    ("bvh/frame_time_1e-320.bvh", ["Frame Time"]),
    ("gltf/nul_uri.gltf", []),
    ("gltf/nan_min.gltf", ["NaN"]),
    ("bvh/huge_value.bvh", ["1e+30", "limit"]),
])
def test_broken_files_are_one_line(run, name, words):
    refused(run, [name], lambda d: [d / name, "-o", d / "out.usda"], *words)


GLTF_WRONG_TYPES = [
    lambda g: g.update(nodes="x"),
    lambda g: g["nodes"][0].update(children="ab"),
    lambda g: g["nodes"][1].update(translation="abc"),
    lambda g: g["nodes"][1].update(translation=[1, "a", 2]),
    lambda g: g["animations"][0]["channels"][0].update(target=7),
    lambda g: [bv.update(byteStride="x") for bv in g["bufferViews"]],
    lambda g: [a.update(sparse=5) for a in g["accessors"]],
    lambda g: [a.update(componentType="x") for a in g["accessors"]],
    lambda g: g["skins"][0].update(joints={"a": 1}),
    lambda g: g["animations"][0].update(samplers=[3]),
]


@pytest.mark.parametrize("k", range(len(GLTF_WRONG_TYPES)))
def test_gltf_wrong_json_types_are_one_line(run, tmp_path, k):
    g = json.loads((HOSTILE / "gltf/walk.gltf").read_text())
    GLTF_WRONG_TYPES[k](g)
    (tmp_path / "bad.gltf").write_text(json.dumps(g))
    rc, _, lines = run([], lambda d: [d / "bad.gltf", "-o", d / "out.glb"], 2)
    assert len(lines) == 1 and "bad.gltf" in lines[0], lines


def test_wrong_key_list_type_falls_back_to_samples(run):
    run(["usd/keys_wrong_type.usda"], lambda d: ["info", d / "usd/keys_wrong_type.usda"], 0)


def test_deep_bvh_is_refused_fast_and_wide_bvh_parses_linearly(run, tmp_path):
    def chain(n, wide):
        lines = ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0", "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"]
        for k in range(n):
            lines += [f"JOINT j{k}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Yrotation Xrotation"]
            lines += ["}"] if wide else []
        lines += [] if wide else ["}"] * n
        lines += ["}", "MOTION", "Frames: 1", "Frame Time: 0.0333333", " ".join(["0"] * (6 + 3 * n))]
        return "\n".join(lines) + "\n"
    (tmp_path / "deep.bvh").write_text(chain(5000, False))
    (tmp_path / "wide.bvh").write_text(chain(limits.MAX_JOINTS - 1, True))
    with _peak_mb() as peak:
        refused(run, [], lambda d: ["info", d / "deep.bvh"], "levels deep", name="deep.bvh")
    assert peak() < 64, f"{peak():.0f} MB allocated before the refusal"
    from usdinbetween.interchange.bvh import read_bvh
    assert len(read_bvh(tmp_path / "wide.bvh").skeleton) == limits.MAX_JOINTS


def test_bad_options_are_one_line(run, tmp_path):
    refused(run, ["bvh/walk.bvh"], lambda d: [d / "bvh/walk.bvh", "--keys", "4", "--seed", "-1"], "--seed")
    refused(run, ["bvh/walk.bvh"], lambda d: [d / "bvh/walk.bvh", "--keys", "6-2"], "out of order")
    (tmp_path / "map.json").write_text("[1, 2, 3]")
    rc, _, lines = run(["bvh/prefixed_extra_joint.bvh"],
                       lambda d: ["info", d / "bvh/prefixed_extra_joint.bvh", "--rig-map", d / "map.json"])
    assert rc == 2 and len(lines) == 1, lines


def test_failed_usd_layer_creation_names_the_output(tmp_path, monkeypatch):
    from usdinbetween.interchange import formats, usd
    clip = formats.read_clip(HOSTILE / "bvh/walk.bvh")
    real = usd._pxr

    class FakeLayer:
        @staticmethod
        def CreateNew(p):
            return None

    def fake():
        Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt = real()

        class S:
            Layer = FakeLayer
            ChangeBlock = Sdf.ChangeBlock
            Path = Sdf.Path
        return Gf, S, Tf, Usd, UsdGeom, UsdSkel, Vt
    monkeypatch.setattr(usd, "_pxr", fake)
    with pytest.raises(InputError) as e:
        usd.write_usd(clip, tmp_path / "out.usda")
    assert "out.usda" in str(e.value) and ".out." not in str(e.value)
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------- 5. messages

def test_bom_bvh_is_read(run):
    run(["bvh/bom.bvh"], lambda d: ["info", d / "bvh/bom.bvh"], 0)


def test_usd_warnings_never_reach_the_user_raw(run, tmp_path):
    (tmp_path / "missing.usda").write_text('#usda 1.0\n(\n    subLayers = [@./nowhere.usda@]\n)\n')
    refused(run, [], lambda d: ["info", d / "missing.usda"], "nowhere.usda", name="missing.usda")


def test_sigterm_during_a_write_leaves_no_temporary_file(tmp_path):
    code = (
        "import os, signal, sys, time\n"
        "from usdinbetween.interchange import fileio\n"
        "fileio.cleanup_on_sigterm()\n"
        f"with fileio.atomic_open({str(tmp_path / 'out.usda')!r}) as f:\n"
        "    f.write('partial')\n"
        "    os.kill(os.getpid(), signal.SIGTERM)\n"
        "    time.sleep(5)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60)
    assert p.returncode == 128 + signal.SIGTERM, p.stderr
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------- 6. sandbox

def test_sandbox_refuses_arcs_outside_the_folder(run, monkeypatch):
    files = ["usd/sandbox/outside_ref.usda", "usd/walk.usda"]
    argv = lambda d: ["info", d / "usd/sandbox/outside_ref.usda"]  # noqa: E731
    run(files, argv, 0)  # without the sandbox: ordinary USD composition
    refused(run, files, lambda d: ["--sandbox"] + argv(d), "sandbox")
    monkeypatch.setenv("USDINBETWEEN_SANDBOX", "1")
    refused(run, files, argv, "sandbox")


def test_gltf_uris_never_leave_the_folder(run, tmp_path):
    g = json.loads((HOSTILE / "gltf/walk.gltf").read_text())
    g["buffers"][0]["uri"] = "../outside.bin"
    (tmp_path / "esc.gltf").write_text(json.dumps(g))
    refused(run, [], lambda d: ["info", d / "esc.gltf"], "leaves", name="esc.gltf")
