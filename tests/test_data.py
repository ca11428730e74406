"""Window extraction (official LaFAN1 rules), split rules, the cache and bad input."""
from __future__ import annotations

import io
import json
import os
import tarfile
from pathlib import Path

import numpy as np
import pytest

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import write_bvh
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.errors import InputError
from usdinbetween.interchange.skeleton import Skeleton, lafan1
from usdinbetween.train import data, splits

SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
J = 22


def synthetic_clip(T, seed=0, fps=30):
    r = np.random.default_rng(seed)
    t = np.arange(T) / 30.0
    ang = r.uniform(0.1, 0.5, (J, 3)) * np.sin(2 * np.pi * r.uniform(0.2, 2, (J, 3)) * t[:, None, None] + r.uniform(0, 6, (J, 3)))
    ang[:, 0, 1] += r.uniform(-1, 1) * t * 2
    rot = quat.from_euler(ang, "zyx")
    root = np.stack([40 * t * r.uniform(-3, 3), 90 + 3 * np.sin(5 * t), 40 * t * r.uniform(-3, 3)], -1)
    return Clip.from_root(lafan1(), rot, root, fps=fps)


def write_set(folder: Path, names_lengths, seed=0):
    for i, (name, T) in enumerate(names_lengths):
        p = folder / name
        p.parent.mkdir(parents=True, exist_ok=True)
        write_bvh(synthetic_clip(T, seed + i), p)


# --- split rules --------------------------------------------------------------------

def test_lafan1_split_by_subject():
    assert splits.classify("aiming1_subject1.bvh", "lafan1") == "train"
    assert splits.classify("x/fallAndGetUp2_subject4.bvh", "lafan1") == "train"
    assert splits.classify("walk1_subject5.bvh", "lafan1") == "test"
    assert splits.classify("walk1_subject6.bvh", "lafan1") is None
    assert splits.classify("walk1.bvh", "lafan1") is None


def test_bandai_split_by_dataset_and_style():
    c = lambda n: splits.classify(n, "bandai")  # noqa: E731
    assert c("dataset-2_raise-up-both-hands_youthful_001.bvh") == "test"
    assert c("dataset-2/dataset-2_walk-turn-left_youthful_012.bvh") == "test"
    assert c("dataset-1_walk-back_normal_001.bvh") == "test"
    assert c("dataset-2_walk_normal_001.bvh") == "train"          # normal is held out in dataset-1 only
    assert c("dataset-1_kick_youthful_001.bvh") == "train"        # youthful in dataset-2 only
    assert c("dataset-1_bow_not-confident_002.bvh") == "train"    # dashes in the style
    assert c("dataset-2_wave-left-hand_elderly_003.bvh") == "train"
    assert c("something_else.bvh") is None
    with pytest.raises(InputError, match="unknown split"):
        splits.classify("a.bvh", "h36m")


def test_empty_folder_and_split_selecting_nothing(tmp_path):
    with pytest.raises(InputError, match="no .bvh files"):
        data.load_windows(tmp_path, "bandai", "test", cache_dir=False)
    write_set(tmp_path, [("walk1_subject5.bvh", 80)])
    with pytest.raises(InputError, match="selects no test file"):
        data.load_windows(tmp_path, "bandai", "test", cache_dir=False)
    with pytest.raises(InputError, match="no such folder"):
        data.load_windows(tmp_path / "missing", "lafan1", "test", cache_dir=False)


# --- contacts -----------------------------------------------------------------------

def test_contact_rule_on_a_hand_made_trajectory():
    T = 6
    gpos = np.zeros((T, J, 3))
    # LeftFoot (3) moves 0.1, 0.2, 0.15, 0, 0.12 cm per frame along X: squared 0.01, 0.04,
    # 0.0225, 0, 0.0144 -> contact when < 0.02: T F F T T, the last frame copies the previous.
    gpos[:, 3, 0] = np.cumsum([0, 0.1, 0.2, 0.15, 0.0, 0.12])
    # RightToe (8) moves 0.11 cm along X and 0.1 along Z every frame: 0.0221, not < 0.02,
    # though each axis alone would be.
    gpos[:, 8, 0] = 0.11 * np.arange(T)
    gpos[:, 8, 2] = 0.1 * np.arange(T)
    c = data.foot_contacts(gpos)
    assert c.shape == (T, 4)
    assert c[:, 0].tolist() == [True, False, False, True, True, True]
    assert c[:, 1].all() and c[:, 2].all()          # LeftToe, RightFoot never move
    assert not c[:, 3].any()


# --- windows ------------------------------------------------------------------------

def test_window_starts_follow_the_official_loop():
    assert data.window_starts(65, 65, 40).tolist() == []
    assert data.window_starts(66, 65, 40).tolist() == [0]
    assert data.window_starts(146, 65, 40).tolist() == [0, 40, 80]   # 80 + 65 < 146
    assert data.window_starts(145, 65, 40).tolist() == [0, 40]       # 80 + 65 == 145: not <
    assert data.window_starts(100, 50, 20).tolist() == [0, 20, 40]


def test_centering_and_facing_by_hand(tmp_path):
    T = 70
    t = np.arange(T)
    phi = 0.7 + 0.02 * t                                  # yaw of the root over time
    rz = quat.from_angle_axis(-np.pi / 2, [0, 0, 1])      # maps local +Y onto +X
    rot = np.zeros((T, J, 4))
    rot[..., 0] = 1.0
    rot[:, 0] = quat.mul(quat.from_angle_axis(phi, [0, 1, 0]), rz)
    root = np.stack([2.0 * t + 5, 90 + 0 * t, -1.0 * t + 3], -1)
    write_bvh(Clip.from_root(lafan1(), rot, root, fps=30), tmp_path / "walk1_subject5.bvh")
    w = data.load_windows(tmp_path, "lafan1", "test", cache_dir=False, progress=False)
    assert len(w) == 1 and w.rot.shape == (1, 65, J, 4) and w.root.shape == (1, 65, 3)
    # Centering: raw mean X over frames 0..64 is 2*32 + 5 = 69, mean Z is -32 + 3 = -29.
    # Facing at frame 9: local +Y -> (cos phi9, 0, -sin phi9); the yaw taking +X there is
    # phi9 about +Y, so the canonical root is R_y(-phi9)(raw - (69, 0, -29)).
    p9 = 0.7 + 0.18
    c, s = np.cos(-p9), np.sin(-p9)
    dx, dz = root[:65, 0] - 69.0, root[:65, 2] + 29.0
    assert np.allclose(w.root[0, :, 0], c * dx + s * dz, atol=1e-4)
    assert np.allclose(w.root[0, :, 2], -s * dx + c * dz, atol=1e-4)
    assert np.allclose(w.root[0, :, 1], 90.0, atol=1e-4)
    # The canonical root rotation at frame 9 is Rz(-90°): facing +X.
    q9 = w.rot[0, 9, 0]
    assert abs(abs(np.dot(q9, rz)) - 1) < 1e-9
    f = quat.rotate(w.grot[0, 9, 0], [0.0, 1.0, 0.0])
    assert f[0] > 0.99 and abs(f[2]) < 1e-6


def test_synthetic_windows_are_canonical(tmp_path):
    write_set(tmp_path, [("d/aiming1_subject5.bvh", 200), ("d/e/run1_subject5.bvh", 150), ("walk1_subject1.bvh", 120)])
    w = data.load_windows(tmp_path, "lafan1", "test", cache_dir=False, progress=False)
    assert len(w) == len(data.window_starts(200, 65, 40)) + len(data.window_starts(150, 65, 40))
    assert sorted(set(w.files)) == ["d/aiming1_subject5.bvh", "d/e/run1_subject5.bvh"]
    assert w.rot.dtype == np.float64 and w.contacts.shape == (len(w), 65, 4) and w.contacts.dtype == bool
    assert np.allclose(w.root[:, :, [0, 2]].mean(axis=1), 0.0, atol=1e-8)
    f = quat.rotate(w.grot[:, 9, 0], np.array([0.0, 1.0, 0.0]))
    f = f[:, [0, 2]] / np.linalg.norm(f[:, [0, 2]], axis=-1, keepdims=True)
    assert np.allclose(f, [1.0, 0.0], atol=1e-8)
    # Hemisphere-continuous local quaternions.
    assert (np.sum(w.rot[:, 1:] * w.rot[:, :-1], axis=-1) >= 0).all()
    # gpos is FK of the canonical windows; it preserves the raw window up to a yaw + shift.
    clip = synthetic_clip(200, 0)
    from usdinbetween.interchange.kinematics import clip_fk
    _, raw = clip_fk(clip)
    i = w.files.index("d/aiming1_subject5.bvh")
    s = int(w.starts[i])
    a = raw[s:s + 65].reshape(-1, 3)
    b = w.gpos[i].reshape(-1, 3)
    assert np.allclose(a[:, 1], b[:, 1], atol=1e-4)
    da = np.linalg.norm(a[:, None, [0, 2]] - a[None, :40, [0, 2]], axis=-1)
    db = np.linalg.norm(b[:, None, [0, 2]] - b[None, :40, [0, 2]], axis=-1)
    assert np.allclose(da, db, atol=1e-3)
    # Contacts come from the raw FK positions.
    assert np.array_equal(w.contacts[i], data.foot_contacts(raw[s:s + 65]))


def test_train_stats_and_float32_training_windows(tmp_path):
    write_set(tmp_path, [("aiming1_subject1.bvh", 130), ("walk2_subject3.bvh", 90), ("walk1_subject5.bvh", 90)])
    x_mean, x_std, offsets = data.train_stats(tmp_path, "lafan1", cache_dir=tmp_path / "c", progress=False)
    assert x_mean.shape == (1, 66, 1) and x_std.shape == (1, 66, 1) and offsets.shape == (J, 3)
    assert np.allclose(offsets, lafan1().offsets, atol=1e-5)
    tr = data.load_windows(tmp_path, "lafan1", "train", cache_dir=tmp_path / "c", progress=False)
    assert tr.rot.dtype == np.float32 and tr.rot.shape[1] == 50
    assert len(tr) == len(data.window_starts(130, 50, 20)) + len(data.window_starts(90, 50, 20))
    g = tr.gpos.reshape(len(tr) * 50, 66)
    assert np.allclose(x_mean[0, :, 0], g.mean(axis=0), atol=1e-3)
    assert np.allclose(x_std[0, :, 0], g.std(axis=0), atol=1e-3)       # population std


def test_short_clips_are_skipped_and_counted(tmp_path):
    write_set(tmp_path, [("a_subject5.bvh", 65), ("b_subject5.bvh", 40), ("c_subject5.bvh", 66)])
    w = data.load_windows(tmp_path, "lafan1", "test", cache_dir=False, progress=False)
    assert len(w) == 1 and w.files == ["c_subject5.bvh"]
    assert sorted(w.skipped) == ["a_subject5.bvh", "b_subject5.bvh"] and w.n_files == 3
    (tmp_path / "c_subject5.bvh").unlink()
    with pytest.raises(InputError, match="shorter than one window"):
        data.load_windows(tmp_path, "lafan1", "test", cache_dir=False, progress=False)


def test_other_skeleton_is_refused_with_the_convert_hint(tmp_path):
    sk = lafan1()
    other = Skeleton(names=["Root"] + sk.names, parents=[-1] + [p + 1 for p in sk.parents],
                     offsets=np.concatenate([np.zeros((1, 3)), sk.offsets]))
    rot = np.zeros((80, 23, 4))
    rot[..., 0] = 1
    write_bvh(Clip.from_root(other, rot, np.zeros((80, 3)), fps=30), tmp_path / "walk1_subject5.bvh")
    with pytest.raises(InputError, match="convert-dataset SRC OUT --rig lafan1"):
        data.load_windows(tmp_path, "lafan1", "test", cache_dir=False)


def test_wrong_frame_rate_is_refused(tmp_path):
    write_bvh(synthetic_clip(100, fps=60), tmp_path / "walk1_subject5.bvh")
    with pytest.raises(InputError, match="30 fps"):
        data.load_windows(tmp_path, "lafan1", "test", cache_dir=False)


def test_real_bandai_bvh_is_refused_until_converted(tmp_path):
    archive = SHARED_DATA / "bandai-namco" / "dataset-1.tar.xz"
    if not archive.is_file():
        pytest.skip(f"{archive} not found (the shared data folder sits beside the repository)")
    with tarfile.open(archive, "r:xz") as tar:
        for m in tar:
            if m.isfile() and m.name.endswith(".bvh"):
                text = tar.extractfile(m).read()
                name = Path(m.name).name
                break
    (tmp_path / "dataset-1").mkdir()
    (tmp_path / "dataset-1" / name).write_bytes(text)
    part = splits.classify(name, "bandai")
    assert part in ("train", "test")
    with pytest.raises(InputError, match="not on the LaFAN1 skeleton.*convert-dataset"):
        data.load_windows(tmp_path, "bandai", part, cache_dir=False)


# --- cache --------------------------------------------------------------------------

def test_a_truncated_cache_is_rebuilt(tmp_path, capsys):
    """A cache file cut short (a full disk, a killed run) is rebuilt, not a BadZipFile traceback."""
    d, cache = tmp_path / "data", tmp_path / "cache"
    write_set(d, [("walk1_subject5.bvh", 120)])
    w1 = data.load_windows(d, "lafan1", "test", cache_dir=cache, progress=False)
    f = next(cache.glob("*.npz"))
    f.write_bytes(f.read_bytes()[:200])
    w2 = data.load_windows(d, "lafan1", "test", cache_dir=cache, progress=False)
    assert np.array_equal(w1.rot, w2.rot)
    assert "rebuilding" in capsys.readouterr().err


def test_cache_is_reused_invalidated_and_versioned(tmp_path, monkeypatch, capsys):
    d = tmp_path / "data"
    cache = tmp_path / "cache"
    write_set(d, [("walk1_subject5.bvh", 120)])
    w1 = data.load_windows(d, "lafan1", "test", cache_dir=cache, progress=False)
    files = list(cache.glob("*.npz"))
    assert len(files) == 1
    calls = []
    real = data.extract_files
    monkeypatch.setattr(data, "extract_files", lambda *a, **k: calls.append(1) or real(*a, **k))
    w2 = data.load_windows(d, "lafan1", "test", cache_dir=cache, progress=False)
    assert calls == [] and np.array_equal(w1.rot, w2.rot) and w2.files == w1.files
    # Touching a file changes the key.
    st = (d / "walk1_subject5.bvh").stat()
    os.utime(d / "walk1_subject5.bvh", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    data.load_windows(d, "lafan1", "test", cache_dir=cache, progress=False)
    assert calls == [1] and len(list(cache.glob("*.npz"))) == 2
    # A cache written with another feature layout is refused with a clear error and left alone.
    path = max(cache.glob("*.npz"), key=lambda p: p.stat().st_mtime_ns)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))
    meta["layout_version"] = data.FEATURE_LAYOUT_VERSION + 100
    arrays["meta"] = np.array(json.dumps(meta))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    path.write_bytes(buf.getvalue())
    with pytest.raises(InputError, match="feature layout"):
        data.load_windows(d, "lafan1", "test", cache_dir=cache, progress=False)
    assert calls == [1]
    with np.load(path) as z:
        assert json.loads(str(z["meta"]))["layout_version"] == data.FEATURE_LAYOUT_VERSION + 100
