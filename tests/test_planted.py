"""footik.planted: the feet the lock holds besides the model's predicted contacts (hand-built
motions: a still foot on the floor, a sliding one, a lifted one)."""
import numpy as np

from usdinbetween.runtime import footik


def test_low_slow_feet_are_planted_fast_or_lifted_ones_are_not():
    T = 10
    g = np.zeros((T, 22, 3))
    lf, lt, rf, rt = footik.CONTACT_JOINTS
    g[:, lf] = [10.0, 8.0, 0.0]                                   # still, at its lowest height
    g[:, lt, 0] = np.arange(T) * 0.5                              # sliding slowly (0.5 cm/frame) on the floor
    g[:, rf, 2] = np.arange(T) * 4.0                              # striding (4 cm/frame): swing
    g[:, rt, 1] = np.r_[0.0, 0.0, np.full(T - 2, 20.0)]           # lifted 20 cm after the second frame
    p = footik.planted(g)
    assert p.shape == (T, 4)
    assert p[:, 0].all() and p[:, 1].all()
    assert not p[:, 2].any()
    assert p[:2, 3].all() and not p[2:, 3].any()


def test_planted_is_soft_at_its_limits():
    T = 6
    g = np.zeros((T, 22, 3))
    lf, lt, rf, rt = footik.CONTACT_JOINTS
    g[:, lf, 0] = np.arange(T) * footik.PLANTED_SPEED_CM          # exactly at the speed limit: half held
    g[:, lt, 1] = footik.PLANTED_HEIGHT_CM                          # exactly at the height limit above the
    g[0, lt, 1] = 0.0                                               # lowest frame: half held (from frame 2;
                                                                    # frame 1 moves up to it)
    g[:, rf, 0] = np.arange(T) * footik.PLANTED_SPEED_CM * (1 + footik.SOFT)   # at the upper end: free
    p = footik.planted(g)
    np.testing.assert_allclose(p[:, 0], 0.5)
    np.testing.assert_allclose(p[2:, 1], 0.5)
    assert p[1, 1] == 0.0
    np.testing.assert_allclose(p[:, 2], 0.0)
    b = footik.CONTACT_BAND
    np.testing.assert_allclose(footik.contact_strength(np.array([0.0, 0.5 - b, 0.5, 0.5 + b, 1.0])), [0, 0, 0.5, 1, 1])


def _sliding_legs():
    """Bent legs, the root gliding forward: both feet slide 0.6 cm per frame (the foot IK
    tests' clip)."""
    from test_inbetween import _sliding_clip
    clip, _ = _sliding_clip()
    return clip.rotations, clip.root_positions, clip.positions, clip.skeleton.parents


def test_the_lock_does_not_jump_when_a_contact_crosses_its_threshold():
    """A contact probability a hair below or above the threshold, or a key nudged by a
    thousandth of a millimetre: the locked legs move by about as much, never by a whole
    frame's sliding (a hard threshold here made Blender's float32 keys and the command
    line's disagree by 1.2 cm)."""
    rot, root, offsets, parents = _sliding_legs()
    T = len(rot)
    out = {}
    for name, c in (("below", 0.5 - 1e-7), ("above", 0.5 + 1e-7)):
        con = np.zeros((T, 4))
        con[6:12] = 1.0
        con[12, :] = c                     # the run's last frame: on or off?
        con[3, :] = c                      # a lone frame before the run
        r = footik.lock_feet(rot, root, con, offsets, parents)
        out[name] = footik.global_positions(r, footik._lpos(root, offsets, T), parents)
    assert np.abs(out["above"] - out["below"]).max() < 1e-4
    # and the lock still holds: inside the run the feet stay where the run began
    g = out["above"]
    for j in footik.CONTACT_JOINTS:
        np.testing.assert_allclose(g[6:12, j], np.repeat(g[6:7, j], 6, axis=0), atol=1e-6)
    # the motion's own planted feet (footik.planted) near the speed limit: the same
    base = footik.global_positions(rot, footik._lpos(root, offsets, T), parents)
    held = []
    for eps in (-1e-6, 1e-6):
        p = footik.planted(base * (footik.PLANTED_SPEED_CM / 0.6 + eps))   # feet sliding at the limit +- eps
        held.append(footik.lock_feet(rot, root, p, offsets, parents))
    assert np.abs(held[0] - held[1]).max() < 1e-4


def test_the_lock_is_linear_in_the_gap_length():
    """A 7 s Frame Time makes a 25-frame BVH a 5,039-frame gap on the model's grid (found by
    the fuzz run: the lock's weights were O(T^2), 10 s and 600 MB). 20,000 frames must stay
    in a few MB (numpy reports its buffers to tracemalloc)."""
    import tracemalloc
    T = 20_000
    s = (np.arange(T) % 40 < 15).astype(float)
    pos = np.zeros((T, 3))
    pos[:, 0] = np.arange(T) * 0.3
    editable = np.ones(T, dtype=bool)
    editable[::30] = False
    tracemalloc.start()
    w, anchor = footik._weights_and_anchors(s, pos, editable, 2)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 20e6, peak                 # the quadratic version needs 3.2 GB per array
    assert w.shape == (T,) and anchor.shape == (T, 3)
    np.testing.assert_allclose(w[[0, 1, 15, 16, 17]], [0.0, 1 / 3, 2 / 3, 1 / 3, 0.0])         # by hand


def test_a_toe_still_landing_is_not_planted():
    """A toe coming down 4 cm/frame with no horizontal motion, within reach of the floor: not
    planted until it stops (held where it first came within reach, it dipped the knee 2.4 cm
    for one frame on the sample walk)."""
    T = 6
    g = np.zeros((T, 22, 3))
    lt = footik.CONTACT_JOINTS[1]
    g[:, lt, 1] = [8.0, 4.0, 0.0, 0.0, 0.0, 0.0]
    p = footik.planted(g)[:, 1]
    assert p[1] == 0.0 and p[2] == 0.0 and np.all(p[3:] == 1.0)


def test_a_predicted_contact_is_held_only_low_and_slow():
    """footik.lockable: a foot hanging 30 cm up (raised and still at the end of A, then
    lowered into B: a transition found it pinned in the air for 18 frames, then dropped 14
    cm/frame into the key) or travelling 4 cm/frame is not held; a foot on the floor sliding
    0.5 cm/frame is; each limit is soft (half held exactly at it)."""
    T = 8
    g = np.zeros((T, 22, 3))
    lf, lt, rf, rt = footik.CONTACT_JOINTS
    g[:, lf, 1] = np.r_[np.full(T - 2, 30.0), 0.0, 0.0]              # hanging, then down (still) on the floor
    g[:, lt, 0] = np.arange(T) * 0.5                                 # sliding on the floor
    g[:, rf, 0] = np.arange(T) * 4.0                                 # travelling
    g[:, rt, 1] = footik.LOCK_HEIGHT_CM                              # exactly at the height limit,
    g[0, rt, 1] = 0.0                                                # above its lowest frame (frame 1 moves up)
    k = footik.lockable(g)
    np.testing.assert_allclose(k[:-1, 0], 0.0)                      # up there, and its drop
    assert k[-1, 0] == 1.0
    np.testing.assert_allclose(k[:, 1], 1.0)
    np.testing.assert_allclose(k[:, 2], 0.0)
    np.testing.assert_allclose(k[2:, 3], 0.5)
    g[:, rf, 0] = np.arange(T) * footik.LOCK_SPEED_CM                # exactly at the speed limit
    np.testing.assert_allclose(footik.lockable(g)[:, 2], 0.5)


def test_a_hold_the_motion_left_far_behind_is_let_go_gradually():
    """A contact run of 20 frames on a joint the motion moves 2 cm/frame (40 cm from its
    anchor at the run's end): the lock's correction w |anchor - pos| changes by at most
    LOCK_SLEW_CM per frame (it fell from 40 cm to 0 in the fade's 3 frames); with a fixed key
    4 frames after the run, it is at most LOCK_RATE_CM times the frames left to the key."""
    T = 30
    s = np.zeros(T)
    s[2:22] = 1.0
    pos = np.zeros((T, 3))
    pos[:, 0] = np.arange(T) * 2.0
    for key in (None, 25):
        editable = np.ones(T, dtype=bool)
        if key is not None:
            editable[key] = False
        w, anchor = footik._weights_and_anchors(s, pos, editable, 2)
        corr = w * np.linalg.norm(anchor - pos, axis=-1)
        assert corr.max() > 10.0                                      # it does hold
        assert np.abs(np.diff(corr)).max() <= footik.LOCK_SLEW_CM + 1e-9
        if key is not None:
            assert np.all(corr <= footik.LOCK_RATE_CM * np.abs(np.arange(T) - key) + 1e-9)


def test_the_lock_holds_predicted_contacts_where_lockable_and_planted_feet_always():
    """footik.lock_contacts, by hand: a predicted contact on a hanging foot is dropped, one on a
    foot on the floor kept, and a still, low foot the model did not predict is held anyway."""
    T = 6
    g = np.zeros((T, 22, 3))
    lf, lt, rf, rt = footik.CONTACT_JOINTS
    g[:, lf, 1] = np.r_[np.full(T - 1, 30.0), 0.0]      # hanging (its lowest frame is the last)
    g[:, lt, 0] = np.arange(T) * 1.5                     # on the floor, sliding 1.5 cm/frame: lockable, not planted
    g[:, rt, 0] = np.arange(T) * 4.0                     # travelling: neither
    predicted = np.zeros((T, 4))
    predicted[:, [0, 1, 3]] = 1.0                        # right foot (2): not predicted, but still and low
    c = footik.lock_contacts(predicted, g)
    np.testing.assert_allclose(c[:-1, 0], 0.0)
    np.testing.assert_allclose(c[:, 1], 1.0)
    np.testing.assert_allclose(c[:, 2], 1.0)
    np.testing.assert_allclose(c[:, 3], 0.0)


def test_no_foot_below_the_floor_by_hand():
    """The sample walk sunk 10 cm on frames 5-14: the clamp lifts each ankle by what its
    lowest foot joint is below floor - margin; the foot keeps its global orientation and
    frames that may not change are left alone."""
    from usdinbetween.interchange.bvh import read_bvh
    from usdinbetween.runtime import footik
    c = read_bvh("samples/walk_lafan1.bvh")
    rot, pos = c.rotations[:20].copy(), c.positions[:20].copy()
    parents = c.skeleton.parents
    g0 = footik.global_positions(rot, pos, parents)
    floor = footik.floor_height(g0, np.arange(20))
    sunk = pos.copy()
    sunk[5:15, 0, 1] -= 10.0
    editable = np.ones(20, bool)
    editable[12:] = False                                   # 12-19 may not change (keys)
    out = footik.keep_above_floor(rot, sunk[:, 0], sunk, parents, floor, editable)
    g = footik.global_positions(out, sunk, parents)
    low = g[:, footik.CONTACT_JOINTS, 1].min(axis=1)
    assert (low[5:12] >= floor - footik.FLOOR_MARGIN_CM - 1e-6).all()
    assert np.array_equal(out[12:], rot[12:]) and np.array_equal(out[:5], rot[:5])
    for foot in (3, 7):
        before = footik.global_rotation(rot, parents, foot)
        after = footik.global_rotation(out, parents, foot)
        assert np.degrees(np.abs(np.arccos(np.clip(np.abs(np.sum(before * after, -1)), 0, 1)) * 2)).max() < 1e-4
    sunk_low = footik.global_positions(rot, sunk, parents)[5:12][:, footik.CONTACT_JOINTS, 1].min(axis=1)
    assert (sunk_low < floor - 5).all()                      # it really was below


def test_later_gaps_keep_the_floor_of_the_keys():
    """Each gap's floor came from its context, whose frames an earlier gap generated: a foot
    left within the 1 cm margin lowered the next gap's floor by as much (the sample walk keyed
    every 30 frames: 13 generated frames 1-2 cm under the keys' lowest foot; the USD sample at
    24 fps 2.9 cm under; found by QA). No generated foot or toe more than the margin under the
    lowest one of the authored frames."""
    from pathlib import Path
    from usdinbetween.interchange import formats
    from usdinbetween.interchange.kinematics import clip_fk
    from usdinbetween.runtime.inbetween import Inbetweener
    c = formats.read_clip(str(Path(__file__).resolve().parents[1] / "samples" / "walk_lafan1.bvh"))
    c.keys[:] = False
    c.keys[:10] = True
    c.keys[9::30] = True
    c.keys[-1] = True
    out, _ = Inbetweener().fill(c)
    _, P = clip_fk(out)
    low = P[:, footik.CONTACT_JOINTS, 1].min(axis=1)
    floor = low[c.keys].min()
    assert low[~c.keys].min() >= floor - footik.FLOOR_MARGIN_CM - 0.05, (low[~c.keys].min(), floor)
