"""The ONNX stepper: agreement with the PyTorch generator, the canonical frame, state
handling, batching and every bad input."""
from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from usdinbetween.interchange import quat
from usdinbetween.interchange.errors import InputError, ModelError
from usdinbetween.interchange.kinematics import fk
from usdinbetween.interchange.skeleton import lafan1
from usdinbetween.runtime import canonical, stepper as stepper_mod
from usdinbetween.runtime.stepper import BatchStepper, StepError, Stepper

from conftest import contract_meta

SK = lafan1()


def canonical_window(make_motion, T, P, seed):
    """A window already in the canonical frame of its last context frame (P - 1), built with
    the training code's canonicalisation (facing) and re-centred on that frame, so the
    stepper's own canonical transform is the identity and its outputs compare directly
    with a rollout of the torch generator."""
    from usdinbetween.train.data import canonicalize
    rot, root = make_motion(T, seed)
    lpos = np.repeat(SK.offsets[None], T, 0)
    lpos[:, 0] = root
    crot, clpos = canonicalize(rot[None], lpos[None], SK.parents, facing_frame=P - 1)
    crot = quat.unroll(crot[0], axis=0)
    croot = clpos[0, :, 0].copy()
    croot[:, [0, 2]] -= croot[P - 1, [0, 2]]
    return crot, croot


def torch_rollout(gen, rot, root, con, P, L, noise):
    import torch
    f = lambda a: torch.tensor(np.asarray(a), dtype=torch.float32)
    with torch.no_grad():
        q, _, r, c = gen.rollout(f(rot), f(root), f(con), P, L, P + L, noise=f(noise))
    return q.numpy(), r.numpy(), c.numpy()


def gpos(rot, root):
    lpos = np.broadcast_to(SK.offsets, rot.shape[:-1] + (3,)).copy()
    lpos[..., 0, :] = root
    return fk(rot, lpos, SK.parents)[1]


# ------------------------------------------------------------------ vs torch

@pytest.mark.parametrize("which", ["tiny_model", "tiny_velocity_model"])
def test_single_matches_torch_rollout_step_by_step(which, request, make_motion):
    tiny_model = request.getfixturevalue(which)
    P, L = 10, 25
    rot, root = canonical_window(make_motion, P + L + 1, P, seed=1)
    con = np.random.default_rng(2).integers(0, 2, (P + L + 1, 4)).astype(float)
    st = Stepper(tiny_model.path)
    noise = 0.5 * np.random.default_rng(3).standard_normal(st.noise_dim)
    h = st.start(rot[:P], root[:P], rot[-1], root[-1], L, context_contacts=con[:P], noise=noise)
    np.testing.assert_allclose(h.yaw[0], [1, 0, 0, 0], atol=1e-9)
    q, r, c = torch_rollout(tiny_model.generator, rot[None], root[None], con[None], P, L, noise[None])
    for i in range(L):
        pose = st.step(h)
        np.testing.assert_allclose(pose.rot, q[0, i], atol=1e-4)
        np.testing.assert_allclose(pose.root, r[0, i], atol=1e-4)
        np.testing.assert_allclose(pose.contacts, c[0, i], atol=1e-4)
    assert np.abs(q[0, -1] - rot[P - 1]).max() > 0.05       # the model moves the pose: not a trivial check
    assert h.done


@pytest.mark.parametrize("which", ["tiny_model", "tiny_velocity_model"])
def test_batch_matches_torch_rollout(which, request, make_motion):
    tiny_model = request.getfixturevalue(which)
    P, L, B = 6, 12, 4
    ws = [canonical_window(make_motion, P + L + 1, P, seed=10 + b) for b in range(B)]
    rot = np.stack([w[0] for w in ws])
    root = np.stack([w[1] for w in ws])
    con = np.random.default_rng(4).integers(0, 2, (B, P + L + 1, 4)).astype(float)
    st = BatchStepper(tiny_model.path)
    noise = 0.5 * np.random.default_rng(5).standard_normal((B, st.noise_dim))
    h = st.start(rot[:, :P], root[:, :P], rot[:, -1], root[:, -1], L, context_contacts=con[:, :P], noise=noise)
    q, r, c = torch_rollout(tiny_model.generator, rot, root, con, P, L, noise)
    for i in range(L):
        pose = st.step(h)
        assert pose.rot.shape == (B, 22, 4)
        np.testing.assert_allclose(pose.rot, q[:, i], atol=1e-4)
        np.testing.assert_allclose(pose.root, r[:, i], atol=1e-4)


def test_set_target_matches_torch_with_new_target(tiny_model, make_motion):
    import torch
    P, L, k, m = 10, 20, 7, 9
    rot, root = canonical_window(make_motion, P + L + 1, P, seed=6)
    rot2, root2 = canonical_window(make_motion, P + L + 1, P, seed=7)
    new_rot, new_root = rot2[-1], root2[-1] + np.array([40.0, 0.0, -25.0])
    con = np.zeros((P, 4))
    st = Stepper(tiny_model.path)
    h = st.start(rot[:P], root[:P], rot[-1], root[-1], L, context_contacts=con)
    got = [st.step(h) for _ in range(k)]
    st.set_target(h, new_rot, new_root, n_frames=m)
    assert h.frames_left[0] == m and h.tta[0] == m + 1          # the tta schedule restarts
    got += [st.step(h) for _ in range(m)]
    with pytest.raises(StepError, match="finished"):
        st.step(h)
    # reference: the torch generator stepped by hand with the same schedule
    gen = tiny_model.generator
    f = lambda a: torch.tensor(np.asarray(a)[None], dtype=torch.float32)
    hh, cc = gen.init_state(1)
    z = torch.zeros(1, st.noise_dim)
    trot, troot = f(rot[-1]), f(root[-1])
    ref = []
    with torch.no_grad():
        cur = (f(rot[0]), f(root[0]), f(con[0]))
        prev = f(root[0])
        for t in range(P + k + m - 1):
            if t < P:
                cur, prev = (f(rot[t]), f(root[t]), f(con[t])), f(root[max(t - 1, 0)])
            if t == P - 1 + k:
                trot = f(canonical.align_hemisphere(new_rot, cur[0].numpy()[0]))
                troot = f(new_root)
            tta = float(P + L - t) if t < P - 1 + k else float(m + 1 - (t - (P - 1 + k)))
            q, r, c, hh, cc, _ = gen.step(cur[0], cur[1], prev, cur[2], trot, troot,
                                          torch.tensor([tta]), z, hh, cc)
            if t >= P - 1:
                ref.append((q.numpy()[0], r.numpy()[0]))
            prev, cur = cur[1], (q, r, c)
    assert len(ref) == len(got) == k + m
    for (q, r), pose in zip(ref, got):
        np.testing.assert_allclose(pose.rot, q, atol=1e-4)
        np.testing.assert_allclose(pose.root, r, atol=1e-4)


# ------------------------------------------------------------------ canonical frame

def test_facing_yaw_by_construction():
    """The facing rule shared by training and the runtime (interchange.features), against
    root rotations built by hand: a known yaw ``a`` after a hips pose whose local +Y (the
    LaFAN1 hips' forward) points at +X, with any twist about that local +Y."""
    from usdinbetween.interchange.features import facing_yaw
    r = np.random.default_rng(0)
    a = r.uniform(-np.pi, np.pi, 500)
    forward_x = quat.from_angle_axis(-np.pi / 2, np.array([0.0, 0.0, 1.0]))      # local +Y -> +X
    twist = quat.from_angle_axis(r.uniform(-np.pi, np.pi, 500), np.array([0.0, 1.0, 0.0]))
    yaw = quat.from_angle_axis(a, np.array([0.0, 1.0, 0.0]))
    q = quat.mul(yaw, quat.mul(forward_x, twist))
    got = facing_yaw(q)
    x = np.array([1.0, 0.0, 0.0])
    # a rotation by a about +Y takes +X to (cos a, 0, -sin a)
    np.testing.assert_allclose(quat.rotate(got, x), np.stack([np.cos(a), 0 * a, -np.sin(a)], -1), atol=1e-9)
    np.testing.assert_allclose(np.abs(quat.dot(got, yaw)), 1.0, atol=1e-9)
    assert canonical.facing_yaw is facing_yaw               # one rule: the runtime does not keep a copy
    # local +Y vertical: no facing, identity (as in training)
    np.testing.assert_allclose(facing_yaw(np.array([1.0, 0, 0, 0])), [1, 0, 0, 0], atol=1e-12)
    # facing exactly -X, inside a batch
    back = quat.from_angle_axis(np.pi / 2, np.array([0.0, 0.0, 1.0]))           # local +Y -> -X
    np.testing.assert_allclose(quat.rotate(facing_yaw(np.stack([back, forward_x])), x), [[-1, 0, 0], [1, 0, 0]],
                               atol=1e-9)


def test_canonical_frame_agrees_with_training_canonicalize(make_motion):
    from usdinbetween.train.data import canonicalize
    T, P = 20, 10
    rot, root = make_motion(T, 3)
    lpos = np.repeat(SK.offsets[None], T, 0)
    lpos[:, 0] = root
    crot, clpos = canonicalize(rot[None], lpos[None], SK.parents, facing_frame=P - 1)
    yaw, origin = canonical.frame_of(rot[P - 1, 0], root[P - 1])
    orot, oroot = canonical.to_canonical(rot, root, yaw, origin)
    # same rotations (up to sign); same positions up to a horizontal translation
    np.testing.assert_allclose(np.abs(quat.dot(orot, crot[0])), 1.0, atol=1e-9)
    d = oroot - clpos[0, :, 0]
    np.testing.assert_allclose(d - d[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(d[:, 1], 0.0, atol=1e-9)
    back = canonical.to_world(orot, oroot, yaw, origin)
    np.testing.assert_allclose(back[0], rot, atol=1e-12)
    np.testing.assert_allclose(back[1], root, atol=1e-9)


def test_far_away_rotated_character_gets_the_same_transition(tiny_onnx, make_motion):
    P, L = 10, 30
    rot, root = make_motion(P + L + 1, 8)
    ang, move = np.radians(137.0), np.array([3000.0, 0.0, -4000.0])     # 50 m away, turned 137 degrees
    rot2, root2 = canonical.rigid_transform(rot, root, ang, move)
    st = Stepper(tiny_onnx)
    a = st.start(rot[:P], root[:P], rot[-1], root[-1], L)
    b = st.start(rot2[:P], root2[:P], rot2[-1], root2[-1], L)
    ra, pa, ca = st.generate(a)
    rb, pb, cb = st.generate(b)
    inv = quat.from_angle_axis(-ang, np.array([0.0, 1.0, 0.0]))
    rb, pb = canonical.to_world(rb, pb - move, inv, np.zeros(3))
    err = np.abs(gpos(ra, pa) - gpos(rb, pb)).max()
    assert err < 1e-4, f"{err} cm"
    assert np.abs(pa[-1] - pa[0]).max() > 1.0      # it moved
    np.testing.assert_allclose(ca, cb, atol=1e-6)


# ------------------------------------------------------------------ state

def test_save_restore_reproduces_the_continuation(tiny_onnx, make_motion):
    rot, root = make_motion(41, 9)
    st = Stepper(tiny_onnx)
    h = st.start(rot[:10], root[:10], rot[40], root[40], 30, sigma=0.5, seed=1)
    for _ in range(5):
        st.step(h)
    state = st.save(h)
    assert all(isinstance(v, np.ndarray) for v in state.values())
    blob = pickle.dumps(state)
    dup = copy.deepcopy(state)
    cont = [st.step(h) for _ in range(10)]
    for s in (pickle.loads(blob), dup, state):
        h2 = st.restore(s)
        again = [st.step(h2) for _ in range(10)]
        for x, y in zip(cont, again):
            np.testing.assert_array_equal(x.rot, y.rot)
            np.testing.assert_array_equal(x.root, y.root)
    # restoring does not share memory with the dict
    h3 = st.restore(state)
    st.step(h3)
    np.testing.assert_array_equal(state["h"], dup["h"])
    with pytest.raises(InputError, match="lacks"):
        st.restore({k: v for k, v in state.items() if k != "h"})


def test_batch_equals_single_runs(tiny_onnx, make_motion):
    st = Stepper(tiny_onnx)
    B = 5
    ms = [make_motion(41, 20 + b) for b in range(B)]
    n = np.array([5, 12, 30, 8, 20])
    noise = 0.5 * np.random.default_rng(0).standard_normal((B, st.noise_dim))
    singles = []
    for b in range(B):
        h = st.start(ms[b][0][:10], ms[b][1][:10], ms[b][0][40], ms[b][1][40], int(n[b]), noise=noise[b])
        singles.append(st.generate(h))
    hb = st.start_batch(np.stack([m[0][:10] for m in ms]), np.stack([m[1][:10] for m in ms]),
                        np.stack([m[0][40] for m in ms]), np.stack([m[1][40] for m in ms]), n, noise=noise)
    poses = []
    while not hb.done.all():
        poses.append(st.step(hb))
    assert len(poses) == n.max()
    with pytest.raises(StepError):
        st.step(hb)
    for b in range(B):
        rb = np.stack([p.rot[b] for p in poses[:n[b]]])
        pb = np.stack([p.root[b] for p in poses[:n[b]]])
        np.testing.assert_allclose(rb, singles[b][0], atol=1e-5)
        np.testing.assert_allclose(pb, singles[b][1], atol=1e-4)
        # finished rows hold their last frame
        np.testing.assert_array_equal(poses[-1].root[b], poses[n[b] - 1].root[b])
    # ragged contexts: start one by one, stack, step together, unstack
    hs = [st.start(ms[b][0][:3 + b], ms[b][1][:3 + b], ms[b][0][40], ms[b][1][40], 6) for b in range(3)]
    refs = [st.generate(st.restore(st.save(x))) for x in hs]
    hb = st.stack(hs)
    got = st.generate(hb)
    for b in range(3):
        np.testing.assert_allclose(got[1][b], refs[b][1], atol=1e-4)
    assert len(st.unstack(hb)) == 3 and st.unstack(hb)[1].done


def test_more_context_than_the_model_uses_takes_the_last_frames(tiny_onnx, make_motion):
    rot, root = make_motion(60, 11)
    st = Stepper(tiny_onnx)
    a = st.generate(st.start(rot[:25], root[:25], rot[50], root[50], 25))
    b = st.generate(st.start(rot[15:25], root[15:25], rot[50], root[50], 25))
    np.testing.assert_array_equal(a[1], b[1])
    c = st.generate(st.start(rot[24:25], root[24:25], rot[50], root[50], 25))   # one frame is enough
    assert np.isfinite(c[1]).all()


def test_noise_seed_and_sigma(tiny_onnx, make_motion):
    rot, root = make_motion(41, 12)
    st = Stepper(tiny_onnx)
    run = lambda **kw: st.generate(st.start(rot[:10], root[:10], rot[40], root[40], 30, **kw))[1]
    np.testing.assert_array_equal(run(sigma=0.5, seed=3), run(sigma=0.5, seed=3))
    assert np.abs(run(sigma=0.5, seed=3) - run(sigma=0.5, seed=4)).max() > 1e-3
    np.testing.assert_array_equal(run(sigma=0.0, seed=3), run(sigma=0.0, seed=4))
    with pytest.raises(InputError, match="sigma"):
        run(sigma=-1.0)


def test_peek_does_not_advance(tiny_onnx, make_motion):
    rot, root = make_motion(41, 13)
    st = Stepper(tiny_onnx)
    h = st.start(rot[:10], root[:10], rot[40], root[40], 3)
    p = st.peek(h)
    q = st.step(h)
    np.testing.assert_array_equal(p.root, q.root)
    st.step(h), st.step(h)
    assert np.isfinite(st.peek(h).root).all()     # past the end: the model's arrival prediction


# ------------------------------------------------------------------ bad inputs

def test_bad_inputs(tiny_onnx, make_motion):
    rot, root = make_motion(41, 14)
    st = Stepper(tiny_onnx)
    ok = dict(context_rot=rot[:10], context_root=root[:10], target_rot=rot[40], target_root=root[40], n_frames=30)

    def start(**kw):
        a = dict(ok)
        a.update(kw)
        return st.start(**a)

    nan_rot = rot[:10].copy()
    nan_rot[3, 5, 1] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        start(context_rot=nan_rot)
    nan_root = root[:10].copy()
    nan_root[9, 0] = np.inf
    with pytest.raises(InputError, match="non-finite"):
        start(context_root=nan_root)
    bad_t = rot[40].copy()
    bad_t[0] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        start(target_rot=bad_t)
    with pytest.raises(InputError, match="non-finite"):
        start(target_root=np.array([0.0, np.nan, 0.0]))
    big = rot[:10].copy()
    big[2, 7] *= 1.5
    with pytest.raises(InputError, match="norm 1.5"):
        start(context_rot=big)
    with pytest.raises(InputError, match="norm"):
        start(target_rot=rot[40] * 0.9)
    near = rot[:10] * (1 + 5e-4)
    a = st.generate(start(context_rot=near))
    b = st.generate(start())
    np.testing.assert_allclose(a[1], b[1], atol=1e-5)
    for n in (0, -3):
        with pytest.raises(InputError, match="at least 1"):
            start(n_frames=n)
    with pytest.warns(UserWarning, match="quality degrades"):
        start(n_frames=4 * st.max_transition + 1)
    with pytest.raises(InputError, match="at least one frame"):
        start(context_rot=rot[:0], context_root=root[:0])
    with pytest.raises(InputError, match="shape"):
        start(context_root=root[:9])
    with pytest.raises(InputError, match="shape"):
        start(target_rot=rot[40, :21])
    with pytest.raises(InputError, match="shape"):
        start(context_rot=rot[0])
    h = start(n_frames=2)
    st.step(h), st.step(h)
    with pytest.raises(StepError, match="finished"):
        st.step(h)
    with pytest.raises(InputError, match="at least 1"):
        st.set_target(h, n_frames=0)
    with pytest.raises(InputError, match="non-finite"):
        st.set_target(h, target_root=np.array([np.nan, 0, 0]))
    st.set_target(h, n_frames=1)      # extending a finished transition is fine
    assert np.isfinite(st.step(h).root).all()


def test_model_file_errors(tmp_path, contract_model, monkeypatch):
    with pytest.raises(ModelError, match="no such model file"):
        Stepper(tmp_path / "missing.onnx")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"this is not a protobuf \x00\x01\x02" * 10)
    with pytest.raises(ModelError, match="not a readable ONNX model"):
        Stepper(junk)
    with pytest.raises(ModelError, match="the model contract expects"):
        Stepper(contract_model("renamed", rename={"tta": "time_to_arrival"}))
    with pytest.raises(ModelError, match=r"rot.*expects float32"):
        Stepper(contract_model("badshape", shapes={"rot": [21, 4]}))
    with pytest.raises(ModelError, match="h.*expects float32"):
        Stepper(contract_model("badhidden", meta=contract_meta(hidden=16)))
    with pytest.raises(ModelError, match="no 'usdinbetween' metadata"):
        Stepper(contract_model("nometa", meta=None))
    with pytest.raises(ModelError, match="not JSON"):
        Stepper(contract_model("badjson", meta="{not json"))
    with pytest.raises(ModelError, match="contract_version 3.*supports contract_version 1 and 2"):
        Stepper(contract_model("v3", meta=contract_meta(contract_version=3)))
    # contract 2 declares prev_rot; metadata and inputs must agree
    with pytest.raises(ModelError, match="says contract_version 2, but the inputs are those of contract 1"):
        Stepper(contract_model("v2", meta=contract_meta(contract_version=2)))
    m = contract_meta()
    del m["contract_version"]
    with pytest.raises(ModelError, match="no contract_version"):
        Stepper(contract_model("nover", meta=m))
    m = contract_meta()
    del m["max_transition"]
    with pytest.raises(ModelError, match="lacks 'max_transition'"):
        Stepper(contract_model("nomax", meta=m))
    monkeypatch.setattr(stepper_mod, "default_model_path", lambda: tmp_path / "models" / "default.onnx")
    with pytest.raises(ModelError, match="no default model is installed.*--model"):
        Stepper()


def test_contract_model_steps_and_nan_outputs_are_refused(contract_model, make_motion):
    rot, root = make_motion(12, 15)
    st = Stepper(contract_model("ok"))
    h = st.start(rot[:10], root[:10], rot[11], root[11], 3)
    p = st.step(h)      # identity step, root moved +1 cm along canonical X (the facing direction)
    np.testing.assert_allclose(np.linalg.norm(p.root - root[9]), 1.0, atol=1e-4)
    st_nan = Stepper(contract_model("nan", nan=True))
    with pytest.raises(ModelError, match="non-finite"):   # already during the warm-up
        st_nan.start(rot[:10], root[:10], rot[11], root[11], 3)
    h = st_nan.start(rot[9:10], root[9:10], rot[11], root[11], 3)   # one context frame: no warm-up step
    with pytest.raises(ModelError, match="non-finite"):
        st_nan.step(h)
    assert np.isfinite(h.root).all()      # nothing was fed back


def test_session_options(tiny_onnx):
    st = Stepper(tiny_onnx)
    assert st.threads == 1
    st4 = Stepper(tiny_onnx, threads=2)
    assert st4.threads == 2
    with pytest.raises(InputError):
        Stepper(tiny_onnx, threads=-1)
    assert st.meta["contract_version"] == 1 and st.context_frames == 10 and st.max_transition == 30


def test_engine_slots_like_the_readme(tiny_onnx, make_motion):
    """The per-tick loop of runtime/models/README.md: characters assigned to rows of one
    batched handle at different times, all stepped in one call, equal single runs."""
    st = Stepper(tiny_onnx)
    batch = st.empty_batch(4)
    assert batch.done.all()
    ms = [make_motion(41, 50 + i) for i in range(2)]
    singles = [st.generate(st.start(m[0][:10], m[1][:10], m[0][40], m[1][40], 8)) for m in ms]
    st.assign(batch, 2, st.start(ms[0][0][:10], ms[0][1][:10], ms[0][0][40], ms[0][1][40], 8))
    got = {2: [], 0: []}
    for tick in range(12):
        if tick == 3:
            st.assign(batch, 0, st.start(ms[1][0][:10], ms[1][1][:10], ms[1][0][40], ms[1][1][40], 8))
        if batch.done.all():
            break
        moving = np.flatnonzero(~batch.done)
        pose = st.step(batch)
        for slot in moving:
            got[int(slot)].append(pose.root[slot])
    np.testing.assert_allclose(np.array(got[2]), singles[0][1], atol=1e-4)
    np.testing.assert_allclose(np.array(got[0]), singles[1][1], atol=1e-4)
    one = st.extract(batch, 2)
    assert not one.batched and one.done
    with pytest.raises(InputError):
        st.assign(batch, 7, one)


# ------------------------------------------------------------------ export variants

def test_clip_plu_is_the_papers_plu():
    torch = pytest.importorskip("torch")
    from usdinbetween.train.export import ClipPLU
    from usdinbetween.train.model import PLU
    x = torch.tensor([-3.0, -1.0, -0.25, 0.0, 0.5, 1.0, 2.0])
    # by hand, alpha 0.1, c 1: x inside [-1, 1], 0.1 x -/+ 0.9 outside
    want = torch.tensor([-1.2, -1.0, -0.25, 0.0, 0.5, 1.0, 1.1])
    torch.testing.assert_close(PLU()(x), want)
    torch.testing.assert_close(ClipPLU(PLU())(x), want)
    y = torch.linspace(-8, 8, 1001)
    torch.testing.assert_close(ClipPLU(PLU())(y), PLU()(y), atol=1e-6, rtol=0)


def test_int8_lstm_export_stays_close_and_has_a_torch_twin(tiny_model, make_motion, tmp_path):
    pytest.importorskip("torch")
    import onnx
    from usdinbetween.train.export import INT8_LSTM, export_onnx, metadata
    from usdinbetween.train.torch_bench import torch_generator
    import warnings
    path = tmp_path / "tiny-int8.onnx"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")             # the TorchScript exporter's notices
        export_onnx(tiny_model.generator, path, metadata(tiny_model.generator, extra={"weights": INT8_LSTM}),
                    int8_lstm=True)
    ops = {n.op_type for n in onnx.load(str(path)).graph.node}
    assert "DynamicQuantizeLSTM" in ops and "LSTM" not in ops
    P, L = 10, 20
    rot, root = canonical_window(make_motion, P + L + 1, P, seed=4)
    out = {}
    for name, p in (("fp32", tiny_model.path), ("int8", path)):
        st = Stepper(p)
        h = st.start(rot[:P], root[:P], rot[-1], root[-1], L)
        out[name] = st.generate(h)
    err = np.abs(out["int8"][0] - out["fp32"][0]).max()
    assert 0 < err < 2e-2, err                      # quantised, and still the same motion
    assert np.abs(out["int8"][1] - out["fp32"][1]).max() < 0.5      # root, cm
    st8 = Stepper(path)
    assert st8.meta["weights"] == INT8_LSTM
    gen, source = torch_generator(st8)              # checked against onnxruntime inside
    assert "int8" in source


def test_ablation_variant_without_tta_or_noise_keeps_the_contract_inputs(tmp_path, make_motion):
    torch = pytest.importorskip("torch")
    import warnings
    from usdinbetween.train.export import INPUTS, export_onnx, metadata
    from usdinbetween.train.model import Generator, ModelConfig
    torch.manual_seed(1)
    gen = Generator(ModelConfig(hidden=16, enc_hidden=16, emb=8, dec_hidden=(16, 16), use_tta=False,
                                use_noise=False), SK.offsets, SK.parents).eval()
    path = tmp_path / "rec.onnx"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        export_onnx(gen, path, metadata(gen))
    st = Stepper(path)                    # the contract check passes: tta and noise are declared
    assert [i.name for i in st._sess.get_inputs()] == INPUTS
    rot, root = make_motion(41, 2)
    h = st.start(rot[:10], root[:10], rot[40], root[40], 12, sigma=0.5, seed=3)
    out = st.generate(h)
    assert out[0].shape == (12, 22, 4) and np.isfinite(out[1]).all()
