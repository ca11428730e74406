"""Every animation in a file (issue 10, item 5): ``info`` lists them, ``--animation`` picks
one on fill / info / preview / convert and ``FILE:NAME`` on transition; the filled clip
replaces its sparse source under the source's own name, the other animations stay as they
were, and transition keeps the file's meshes and other animations. Bad names, frame rates
and key times: one line, exit 2, nothing written.

The files are written by the tests from the LaFAN1 walk in samples/ (real capture): three
clips of different lengths named Idle, Walk and Run in one glTF, and two SkelAnimations
in one USD stage.
"""
import json
import struct
from pathlib import Path

import numpy as np
import pytest

from usdinbetween.interchange import formats
from usdinbetween.interchange.bvh import read_bvh, write_bvh
from usdinbetween.interchange.gltf import write_gltf
from usdinbetween.interchange.usd import write_usd
from usdinbetween.runtime import cli

SAMPLE = Path(__file__).resolve().parents[1] / "samples" / "walk_lafan1.bvh"
LENGTHS = {"Idle": 31, "Walk": 61, "Run": 46}


def clips():
    walk = read_bvh(SAMPLE)
    out = {}
    for i, (name, T) in enumerate(LENGTHS.items()):
        c = walk.slice(20 * i, 20 * i + T)
        keys = np.zeros(T, dtype=bool)
        keys[:10] = True
        keys[[T // 2, T - 1]] = True
        out[name] = c.copy(keys=keys, name=name)
    return out


def glb_json(path):
    data = Path(path).read_bytes()
    n = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + n])


@pytest.fixture()
def three_glb(tmp_path):
    cs = clips()
    a, b, c = tmp_path / "a.glb", tmp_path / "b.glb", tmp_path / "anims.glb"
    write_gltf(cs["Idle"], a, animation_name="Idle")
    write_gltf(cs["Walk"], b, template=a, animation_name="Walk")
    write_gltf(cs["Run"], c, template=b, animation_name="Run")
    a.unlink()
    b.unlink()
    return c


@pytest.fixture()
def two_usd(tmp_path):
    cs = clips()
    a, b = tmp_path / "walk.usda", tmp_path / "anims.usda"
    write_usd(cs["Walk"], a, animation_name="Walk")
    write_usd(cs["Run"], b, template=a, animation_name="Run")      # sublayers walk.usda, binds Run
    return b


def test_info_lists_every_animation_and_reads_the_chosen_one(three_glb, capsys):
    assert cli.main(["info", str(three_glb)]) == 0
    out = capsys.readouterr().out
    assert "animations: 3" in out and "Idle  (read, default)" in out and " Walk" in out and " Run" in out
    assert f"{LENGTHS['Idle']} frames" in out
    assert cli.main(["info", str(three_glb), "--animation", "Run"]) == 0
    out = capsys.readouterr().out
    assert f"{LENGTHS['Run']} frames" in out and "Run  (read)" in out


def test_fill_replaces_the_chosen_glb_animation_in_place(tmp_path, three_glb):
    before = {n: formats.read_clip(three_glb, animation=n) for n in LENGTHS}
    g0 = glb_json(three_glb)
    out = tmp_path / "filled.glb"
    assert cli.main(["fill", str(three_glb), "--animation", "Walk", "-o", str(out)]) == 0
    g = glb_json(out)
    assert [a["name"] for a in g["animations"]] == ["Idle", "Walk", "Run"]        # no extra 'inbetween'
    assert len(g["meshes"]) == len(g0["meshes"]) and len(g["skins"]) == len(g0["skins"])
    after = {n: formats.read_clip(out, animation=n) for n in LENGTHS}
    for n in ("Idle", "Run"):                                                      # untouched
        assert np.array_equal(after[n].rotations, before[n].rotations)
        assert np.array_equal(after[n].positions, before[n].positions)
        assert np.array_equal(after[n].keys, before[n].keys)
    w0, w1 = before["Walk"], after["Walk"]
    k = w0.keys
    assert w1.num_frames == LENGTHS["Walk"] and np.array_equal(w1.keys, k)
    assert np.abs(w1.rotations[k] - w0.rotations[k]).max() < 1e-6      # float32 in the file, as read
    assert np.abs(w1.positions[k] - w0.positions[k]).max() < 1e-5
    assert np.abs(w1.positions[~k, 0] - w0.positions[~k, 0]).max() > 0.1           # the gaps were generated
    from test_gltf import assert_valid
    assert_valid(out)


def test_transition_between_two_animations_of_one_file_keeps_the_file(tmp_path, three_glb):
    out = tmp_path / "walk_run.glb"
    n = 12
    assert cli.main(["transition", f"{three_glb}:Walk", f"{three_glb}:Run", "--frames", str(n), "-o", str(out)]) == 0
    g = glb_json(out)
    assert [a["name"] for a in g["animations"]] == ["Idle", "Walk", "Run", "Walk_to_Run"]
    assert len(g["meshes"]) == len(glb_json(three_glb)["meshes"])
    t = formats.read_clip(out, animation="Walk_to_Run")
    walk = formats.read_clip(three_glb, animation="Walk")
    assert t.num_frames == LENGTHS["Walk"] + n + LENGTHS["Run"]
    assert np.abs(t.rotations[:LENGTHS["Walk"]] - walk.rotations).max() < 1e-6    # A is kept
    from test_gltf import assert_valid
    assert_valid(out)


def test_usd_fill_replaces_the_chosen_skelanimation(tmp_path, two_usd, capsys):
    assert cli.main(["info", str(two_usd)]) == 0
    out = capsys.readouterr().out
    assert "animations: 2" in out and "/Skeleton/Walk" in out and "/Skeleton/Run  (read, default)" in out
    run0 = formats.read_clip(two_usd)
    walk0 = formats.read_clip(two_usd, animation="Walk")
    out = tmp_path / "filled.usda"
    assert cli.main(["fill", str(two_usd), "--animation", "Walk", "-o", str(out)]) == 0
    names, _ = formats.list_animations(out)
    assert sorted(Path(n).name for n in names) == ["Run", "Walk"]                 # replaced, not added
    walk1 = formats.read_clip(out, animation="Walk")
    assert walk1.meta["animation_path"] == walk0.meta["animation_path"]
    k = walk0.keys
    assert np.array_equal(walk1.keys, k) and walk1.num_frames == walk0.num_frames == LENGTHS["Walk"]
    assert np.abs(walk1.rotations[k] - walk0.rotations[k]).max() < 1e-6
    assert np.abs(walk1.positions[k] - walk0.positions[k]).max() < 1e-5
    assert np.abs(walk1.positions[~k, 0] - walk0.positions[~k, 0]).max() > 0.1
    run1 = formats.read_clip(out, animation="Run").slice(0, LENGTHS["Run"])   # the stage now spans Walk's 61 frames
    assert np.array_equal(run1.rotations, run0.rotations) and np.array_equal(run1.positions, run0.positions)
    from test_usd import validation_errors
    assert validation_errors(out) == []


def test_preview_and_convert_take_animation(tmp_path, three_glb, capsys):
    png = tmp_path / "run.png"
    assert cli.main(["preview", str(three_glb), "--animation", "Run", "-o", str(png), "--frames", "2"]) == 0
    assert png.stat().st_size > 1000
    bvh = tmp_path / "run.bvh"
    assert cli.main(["convert", str(three_glb), str(bvh), "--animation", "Run"]) == 0
    assert read_bvh(bvh).num_frames == LENGTHS["Run"]


# ---------------------------------------------------------------- bad input

def _refused(capsys, argv, *must):
    rc = cli.main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    for m in must:
        assert m in err, err
    return err


def test_unknown_animation_names_the_ones_there_are(tmp_path, three_glb, two_usd, capsys):
    out = tmp_path / "x.glb"
    for argv in (["fill", str(three_glb), "--animation", "Jump", "-o", str(out)],
                 ["info", str(three_glb), "--animation", "Jump"],
                 ["preview", str(three_glb), "--animation", "Jump", "-o", str(tmp_path / "x.png")],
                 ["transition", f"{three_glb}:Walk", f"{three_glb}:Jump", "--frames", "5", "-o", str(out)]):
        _refused(capsys, argv, "'Jump'", "Idle", "Walk", "Run")
    _refused(capsys, ["fill", str(two_usd), "--animation", "Jump", "-o", str(tmp_path / "x.usda")],
             "'Jump'", "/Skeleton/Walk", "/Skeleton/Run")
    bvh = tmp_path / "take.bvh"
    write_bvh(clips()["Walk"], bvh)
    _refused(capsys, ["fill", str(bvh), "--animation", "Run", "--keys", "10", "-o", str(tmp_path / "x.bvh")],
             "one animation")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith("x")]


@pytest.mark.parametrize("frame_time", ["0", "-0.04", "nan"])
def test_bvh_frame_rate_zero_negative_or_nan(tmp_path, capsys, frame_time):
    src = tmp_path / "take.bvh"
    write_bvh(clips()["Walk"], src)
    text = src.read_text().splitlines()
    i = next(k for k, line in enumerate(text) if line.startswith("Frame Time"))
    text[i] = f"Frame Time: {frame_time}"
    src.write_text("\n".join(text) + "\n")
    out = tmp_path / "out.bvh"
    _refused(capsys, ["fill", str(src), "--keys", "10", "-o", str(out)], str(src), "Frame Time")
    assert not out.exists()


@pytest.mark.parametrize("tcps", ["0", "-24"])
def test_usd_frame_rate_zero_or_negative(tmp_path, capsys, tcps):
    src = tmp_path / "take.usda"
    write_usd(clips()["Walk"], src)
    text = src.read_text().replace("timeCodesPerSecond = 30", f"timeCodesPerSecond = {tcps}")
    assert f"timeCodesPerSecond = {tcps}" in text
    src.write_text(text)
    out = tmp_path / "out.usda"
    _refused(capsys, ["fill", str(src), "-o", str(out)], str(src), "frame rate")
    assert not out.exists()


def test_key_times_out_of_order_or_repeated(tmp_path, capsys):
    c = clips()["Walk"]
    src = tmp_path / "take.usda"
    write_usd(c, src)
    text = src.read_text()
    kt = "[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 30, 60]"
    assert kt in text
    for bad in ("[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 60, 30]", "[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 30, 30, 60]"):
        src.write_text(text.replace(kt, bad))
        _refused(capsys, ["fill", str(src), "-o", str(tmp_path / "out.usda")], str(src), "not increasing")
    bvh = tmp_path / "take.bvh"
    write_bvh(c, bvh)
    for spec in ("0-9,40,30", "0-9,30,30", "0-9,5"):
        _refused(capsys, ["fill", str(bvh), "--keys", spec, "-o", str(tmp_path / "out.bvh")], "increasing order")
    assert not (tmp_path / "out.usda").exists() and not (tmp_path / "out.bvh").exists()
