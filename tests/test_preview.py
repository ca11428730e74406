"""runtime.preview: PNG strips and GIF animations of a clip, and cmd_preview's checks."""
import argparse
import struct

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from usdinbetween.interchange.bvh import write_bvh  # noqa: E402
from usdinbetween.interchange.errors import InputError  # noqa: E402
from usdinbetween.runtime.preview import cmd_preview, preview  # noqa: E402

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(path):
    """(width, height) from the IHDR chunk, after checking the PNG signature."""
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_png_strip_with_keys(tmp_path, make_clip):
    clip = make_clip(61, seed=3, keys=list(range(10)) + [40, 60])
    out = tmp_path / "strip.png"
    drawn = preview(clip, out, title="synthetic")
    assert out.stat().st_size > 5000
    w, h = png_size(out)
    assert w > 4 * h > 0  # a strip of panels side by side
    assert len(drawn) == 8 and drawn[0] == 0 and drawn[-1] == 60
    assert any(clip.keys[f] for f in drawn) and not all(clip.keys[f] for f in drawn)
    assert not list(tmp_path.glob(".strip.*"))  # no temporary file left behind


def test_png_frames_list_and_count(tmp_path, make_clip):
    clip = make_clip(30, seed=1, keys=[0, 29])
    assert preview(clip, tmp_path / "a.png", frames=[0, 5, 29]) == [0, 5, 29]
    assert len(preview(clip, tmp_path / "b.png", frames=4)) == 4
    png_size(tmp_path / "a.png")
    with pytest.raises(InputError, match="outside"):
        preview(clip, tmp_path / "c.png", frames=[0, 30])
    assert not (tmp_path / "c.png").exists()


def test_gif_animation(tmp_path, make_clip):
    pytest.importorskip("PIL")
    clip = make_clip(12, seed=2, keys=[0, 11])
    out = tmp_path / "anim.gif"
    drawn = preview(clip, out)
    assert drawn == list(range(12))
    data = out.read_bytes()
    assert data[:6] in (b"GIF89a", b"GIF87a") and len(data) > 2000
    from PIL import Image
    with Image.open(out) as im:
        assert im.n_frames == 12


@pytest.mark.parametrize("name", ["out.jpg", "out.usda", "out"])
def test_bad_extension(tmp_path, make_clip, name):
    clip = make_clip(10, seed=0)
    with pytest.raises(InputError, match=r"\.png.*\.gif"):
        preview(clip, tmp_path / name)
    assert list(tmp_path.iterdir()) == []


def test_non_finite_clip_refused(tmp_path, make_clip):
    clip = make_clip(10, seed=0)
    clip.rotations[3, 2] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        preview(clip, tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_cmd_preview(tmp_path, make_clip, capsys):
    clip = make_clip(20, seed=4)
    src = tmp_path / "take.bvh"
    write_bvh(clip, src)
    out = tmp_path / "take.png"
    assert cmd_preview(argparse.Namespace(file=str(src), output=str(out), frames=3)) == 0
    png_size(out)
    assert "3 frames drawn" in capsys.readouterr().out
    # default output beside the input
    assert cmd_preview(argparse.Namespace(file=str(src), output=None, frames=None)) == 0
    png_size(tmp_path / "take.preview.png")
    with pytest.raises(InputError, match=r"\.png.*\.gif"):
        cmd_preview(argparse.Namespace(file=str(src), output=str(tmp_path / "take.mp4"), frames=None))
    with pytest.raises(InputError, match="no such file"):
        cmd_preview(argparse.Namespace(file=str(tmp_path / "missing.bvh"), output=str(out), frames=None))


@pytest.mark.parametrize("fps", [24.0, 30000 / 1001, 60.0, 120.0])
def test_gif_plays_at_the_clips_real_speed(tmp_path, make_clip, fps):
    """The GIF's delays (whole centiseconds) add up to the clip's duration, and no frame is
    shorter than 2 cs (players stretch shorter delays to 10 cs)."""
    pytest.importorskip("PIL")
    from PIL import Image
    n = int(fps / 2)
    clip = make_clip(n + 1, seed=2, keys=[0, n], fps=fps)   # half a second and one frame
    out = tmp_path / "speed.gif"
    drawn = preview(clip, out)
    with Image.open(out) as im:
        delays = []
        for k in range(im.n_frames):
            im.seek(k)
            delays.append(im.info["duration"])
    stride = drawn[1] - drawn[0]
    assert sum(delays) == pytest.approx(1000.0 * len(drawn) * stride / fps, abs=10.0)
    assert min(delays) >= 20
    assert stride == (1 if fps < 50 else int(np.ceil(fps / 50)))


def test_png_pixels_show_the_bones_where_the_joints_are(tmp_path, make_clip):
    """One panel of a key frame: the bone-coloured pixels span the skeleton as an
    orthographic camera (azimuth 35, elevation 12 deg, computed here) projects it, and every
    bone's midpoint is drawn."""
    PIL = pytest.importorskip("PIL.Image")
    from usdinbetween.interchange.kinematics import clip_fk
    clip = make_clip(5, seed=5)
    out = tmp_path / "one.png"
    preview(clip, out, frames=[2])
    img = np.asarray(PIL.open(out).convert("RGB")).astype(int)
    H = img.shape[0]
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    orange = (r > 200) & (r - b > 70) & (g < 200)            # the key colour #e66100, blended with white
    orange[:int(0.14 * H)] = False                           # titles above the panel
    orange[int(0.95 * H):] = False                           # the legend below it
    ys, xs = np.nonzero(orange)
    assert len(xs) > 300, "no bones drawn"
    _, gp = clip_fk(clip)
    p = gp[2]
    az, el = np.radians(35.0), np.radians(12.0)
    right = np.array([np.cos(az), 0.0, -np.sin(az)])
    toward = np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
    up = np.cross(toward, right)
    sx, sy = p @ right, p @ up
    kx = (xs.max() - xs.min()) / (sx.max() - sx.min())
    ky = (ys.max() - ys.min()) / (sy.max() - sy.min())
    assert abs(kx / ky - 1) < 0.1, (kx, ky)                  # equal aspect: the same scale both ways
    k = 0.5 * (kx + ky)

    def pixel(x, y):
        return int(round(xs.min() + (x - sx.min()) * k)), int(round(ys.max() - (y - sy.min()) * k))

    parents = clip.skeleton.parents
    missing = []
    for j in range(1, len(parents)):
        pj = parents[j]
        mx, my = pixel(0.5 * (sx[j] + sx[pj]), 0.5 * (sy[j] + sy[pj]))
        if not orange[my - 3:my + 4, mx - 3:mx + 4].any():
            missing.append(clip.skeleton.names[j])
    assert not missing, f"bones not drawn at their joints: {missing}"
