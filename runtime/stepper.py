"""The ONNX stepper: one generator step per call, with the LSTM state owned by the host.

    st = Stepper()                                   # runtime/models/default.onnx, 1 thread
    h = st.start(ctx_rot, ctx_root, key_rot, key_root, n_frames=30)
    for _ in range(30):
        pose = st.step(h)                            # Pose(rot (22,4), root (3,), contacts (4,))

The model contract is ``usdinbetween.train.export`` (inputs rot, root, prev_root, contacts,
target_rot, target_root, tta, noise, h, c; outputs next_rot, next_root, next_contacts,
h_out, c_out; JSON metadata under the ONNX metadata key ``usdinbetween``; contract 2 adds the
input prev_rot, the previous input frame's rotations, for models whose base step carries on
the current velocity). A transition is
run exactly as ``Generator.rollout`` of the training code: the LSTM starts from zero and is
warmed up teacher-forced over the context frames (frame t with ``prev_root`` = root[t-1],
root[0] for t = 0, i.e. zero velocity), then each step feeds back the prediction, with
``prev_root`` the previous input root. For P context frames and an n-frame transition the
target is frame ``P + n`` and the input frame t gets ``tta = P + n - t`` (the last context
frame: n + 1, the last generated frame's input: 2). ``z_target`` (``noise``) is
``sigma * N(0, I)``, drawn once per transition.

Everything the caller passes and gets back is in world space (centimetres, Y up, 30 fps,
local quaternions w-first on the LaFAN1 skeleton). The stepper moves each transition into
the canonical frame of its last context frame (:mod:`.canonical`) and back, so where a
character stands and which way it faces does not change its transition.

The hot loop allocates nothing for onnxruntime: every handle owns pre-allocated float32
input and output buffers bound once through an ``IOBinding``; after a step the outputs are
copied into the inputs in place. ``BatchStepper`` (or :meth:`Stepper.start_batch`) steps B
characters, each with its own state, target, time-to-arrival and noise, in one
onnxruntime call.

Never imports torch.
"""
from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from usdinbetween.interchange import quat
from usdinbetween.interchange.errors import InputError, ModelError, UsdInbetweenError
from usdinbetween.interchange.features import VELFACTOR, soft_foot_contacts
from usdinbetween.interchange.skeleton import Skeleton, lafan1

from . import canonical
from .footik import global_positions

NJ = 22
INPUTS = ("rot", "root", "prev_root", "contacts", "target_rot", "target_root", "tta", "noise", "h", "c")
CONTRACTS = {1: INPUTS, 2: INPUTS + ("prev_rot",)}     # contract version -> its inputs
SUPPORTED = " or ".join(map(str, CONTRACTS))             # for messages: "1 or 2"
OUTPUTS = ("next_rot", "next_root", "next_contacts", "h_out", "c_out")
META_KEY = "usdinbetween"
UNIT_TOL = 1e-3          # quaternions with | |q| - 1 | below this are normalised, others rejected
LONG_FACTOR = 4          # n_frames above LONG_FACTOR * max_transition warns
MODEL_HINT = "pass --model FILE.onnx (see runtime/models/README.md for how to get one)"


class StepError(UsdInbetweenError, RuntimeError):
    """The stepper was asked for something its state does not allow (e.g. stepping a
    finished transition)."""


def _own_errors(fn):
    """Arguments numpy cannot take (strings, objects, ragged lists) raise InputError naming
    the call, never numpy's own TypeError / ValueError."""
    import functools

    @functools.wraps(fn)
    def wrapper(*args, **kw):
        try:
            return fn(*args, **kw)
        except UsdInbetweenError:
            raise
        except (TypeError, ValueError, IndexError) as e:
            raise InputError(f"{fn.__name__}: an argument is not an array of numbers of the documented shape "
                             f"({' '.join(str(e).split())[:120]})") from None
    return wrapper


@dataclass
class Pose:
    """One frame in world space: local quaternions ``rot`` (22, 4) w-first, root position
    ``root`` (3,) in cm and contact probabilities ``contacts`` (4,) [LeftFoot, LeftToe,
    RightFoot, RightToe]. Batched steps give (B, 22, 4), (B, 3), (B, 4)."""

    rot: np.ndarray
    root: np.ndarray
    contacts: np.ndarray


def default_model_path() -> Path:
    """The default shipped model's file from the installed package data (may not exist)."""
    from .registry import default_name, index, models_dir
    return models_dir() / index()["models"][default_name()]["file"]


# --------------------------------------------------------------------- input checks

MAX_POSITION_CM = 1e7     # 100 km: the command line's limit too (interchange.limits.MAX_ABS_VALUE)


def check_quats(q, what: str) -> np.ndarray:
    """float64 unit quaternions from ``q``: near-unit ones (| |q| - 1 | < 1e-3) are
    normalised; NaN, infinities and others raise InputError naming the first bad one."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise InputError(f"{what}: quaternions must have 4 components (w, x, y, z); got shape {q.shape}")
    if not np.isfinite(q).all():
        idx = np.argwhere(~np.isfinite(q).all(axis=-1))[0]
        raise InputError(f"{what}: non-finite quaternion at index {tuple(int(i) for i in idx)}")
    n = np.linalg.norm(q, axis=-1)
    bad = np.abs(n - 1.0) >= UNIT_TOL
    if bad.any():
        idx = np.argwhere(bad)[0]
        raise InputError(f"{what}: quaternion at index {tuple(int(i) for i in idx)} has norm {n[tuple(idx)]:.6g}; "
                         f"local rotations must be unit quaternions (w, x, y, z)")
    return q / n[..., None]


def check_points(p, what: str, shape: tuple) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.shape != shape:
        raise InputError(f"{what}: shape {p.shape}, expected {shape}")
    if not np.isfinite(p).all():
        idx = np.argwhere(~np.isfinite(p))[0]
        raise InputError(f"{what}: non-finite value at index {tuple(int(i) for i in idx)}")
    far = np.abs(p) > MAX_POSITION_CM
    if far.any():   # float32 in the graph: 1e9 cm rounds to 64 cm steps, 1e30 overflows
        idx = tuple(int(i) for i in np.argwhere(far)[0])
        raise InputError(f"{what}: {p[idx]:g} cm at index {idx} is beyond +-{MAX_POSITION_CM:g} cm (positions are "
                         "centimetres, Y up; a world this large needs a local origin)")
    return p


def _shape(a, what: str, shape: tuple) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape != shape:
        raise InputError(f"{what}: shape {a.shape}, expected {shape}")
    return a


def contacts_from_positions(gpos: np.ndarray, velfactor: float = VELFACTOR) -> np.ndarray:
    """The training contact rule (:func:`usdinbetween.interchange.features.foot_contacts`)
    as float model inputs (..., T, 4), with a soft edge around its threshold
    (:func:`~usdinbetween.interchange.features.soft_foot_contacts`): 0 or 1 as in training
    except for a foot moving at about the threshold speed."""
    return soft_foot_contacts(gpos, velfactor=velfactor)


# --------------------------------------------------------------------- the handle

class Handle:
    """The state of one transition (or of B of them, for a batched handle): LSTM ``h``/``c``,
    the current input frame (the last frame generated, or the last context frame) and the
    one before it, target, time-to-arrival, noise, frames left, and the rigid canonical
    frame (``yaw``, ``origin``) of each row. Buffers are float32 in the canonical frame.
    Use :meth:`Stepper.save` for a plain, picklable copy."""

    _IN = ("rot", "root", "prev_root", "contacts", "target_rot", "target_root", "tta", "noise", "h", "c", "prev_rot")
    _OUT = ("o_rot", "o_root", "o_contacts", "o_h", "o_c")

    def __init__(self, batch: int, hidden: int, noise_dim: int, batched: bool):
        B, H, N = int(batch), int(hidden), int(noise_dim)
        f = np.float32
        self.batched = bool(batched)
        self.rot = np.zeros((B, NJ, 4), f)
        self.root = np.zeros((B, 3), f)
        self.prev_root = np.zeros((B, 3), f)
        self.prev_rot = np.zeros((B, NJ, 4), f)      # read by contract-2 models only
        self.contacts = np.zeros((B, 4), f)
        self.target_rot = np.zeros((B, NJ, 4), f)
        self.target_root = np.zeros((B, 3), f)
        self.tta = np.zeros((B,), f)
        self.noise = np.zeros((B, N), f)
        self.h = np.zeros((B, H), f)
        self.c = np.zeros((B, H), f)
        self.o_rot = np.zeros((B, NJ, 4), f)
        self.o_root = np.zeros((B, 3), f)
        self.o_contacts = np.zeros((B, 4), f)
        self.o_h = np.zeros((B, H), f)
        self.o_c = np.zeros((B, H), f)
        self.frames_left = np.zeros((B,), np.int64)
        self.frames_done = np.zeros((B,), np.int64)
        self.yaw = np.tile([1.0, 0.0, 0.0, 0.0], (B, 1))
        self.origin = np.zeros((B, 3))
        self.sign = np.ones((B, NJ))                 # caller's quaternion signs (see Stepper._start)
        self._R = np.tile(np.eye(3), (B, 1, 1))      # yaw as a matrix, for the per-step world mapping
        self._L = np.tile(np.eye(4), (B, 1, 1))      # left multiplication by yaw
        self._io = None
        self._owner = None

    def _set_frame(self, yaw, origin) -> None:
        self.yaw[...] = yaw
        self.origin[...] = origin
        w, x, y, z = (self.yaw[:, i] for i in range(4))
        self._L[...] = np.stack([np.stack([w, -x, -y, -z], -1), np.stack([x, w, -z, y], -1),
                                 np.stack([y, z, w, -x], -1), np.stack([z, -y, x, w], -1)], -2)
        self._R[...] = quat.to_matrix(self.yaw)

    @property
    def batch(self) -> int:
        return int(self.rot.shape[0])

    @property
    def done(self):
        """True when every frame has been generated (per row for a batched handle)."""
        d = self.frames_left <= 0
        return d if self.batched else bool(d[0])

    @property
    def pose(self) -> Pose:
        """The current frame in world space: the last generated one, or the last context
        frame before the first step."""
        rot = self.rot.astype(np.float64) * self.sign[..., None]
        rot[:, 0] = np.matmul(self._L, rot[:, 0, :, None])[..., 0]
        root = np.matmul(self._R, self.root[:, :, None].astype(np.float64))[..., 0]
        root += self.origin
        p = Pose(rot, root, self.contacts.astype(np.float64))
        return p if self.batched else Pose(p.rot[0], p.root[0], p.contacts[0])

    def __repr__(self) -> str:
        if self.batched:
            return f"<Handle batch={self.batch} frames_left={self.frames_left.tolist()}>"
        return f"<Handle frames_done={int(self.frames_done[0])} frames_left={int(self.frames_left[0])}>"


# --------------------------------------------------------------------- the stepper

class Stepper:
    """An ONNX generator behind a per-frame API. ``model_path``: a shipped model's name
    (``usdinbetween models`` lists them), a path to an ONNX file, or None for the default. ``threads``: onnxruntime intra-op threads
    (default 1, which leaves the host application's other cores alone; on the 2-core
    benchmark machine 2 threads cut the batch-1 step by about 40 % and help big batches;
    0: onnxruntime's default)."""

    def __init__(self, model_path=None, threads: int | None = None, providers=None):
        import onnxruntime as ort

        from .registry import resolve
        if model_path is None:
            path = default_model_path()
            if not path.is_file():
                raise ModelError(f"no default model is installed ({path} does not exist); {MODEL_HINT}")
        else:
            path = resolve(model_path)          # a shipped model's name, or a path
        self.path = path
        so = ort.SessionOptions()
        n = 1 if threads is None else int(threads)
        if n < 0:
            raise InputError(f"threads must be >= 0 (0: onnxruntime's default); got {threads}")
        so.intra_op_num_threads = n
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        so.log_severity_level = 3
        self.threads = n
        try:
            self._sess = ort.InferenceSession(str(path), sess_options=so,
                                              providers=list(providers or ["CPUExecutionProvider"]))
        except Exception as e:  # onnxruntime raises its own exception types
            msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise ModelError(f"{path}: not a readable ONNX model ({msg[:300]}); expected an ONNX step graph "
                             f"exported by `python -m usdinbetween.train export`") from None
        self.meta = self._validate(path)
        self.contract = int(self.meta["contract_version"])
        self._inputs = CONTRACTS[self.contract]
        self.hidden = int(self.meta["hidden"])
        self.noise_dim = int(self.meta["noise_dim"])
        self.context_frames = int(self.meta["context_frames"])
        self.max_transition = int(self.meta["max_transition"])
        self.fps = float(self.meta.get("fps", 30))
        sk = self.meta["skeleton"]
        ref = lafan1()
        offsets = np.asarray(sk.get("offsets", ref.offsets), dtype=np.float64).reshape(NJ, 3)
        self.skeleton = Skeleton(names=sk["joints"], parents=sk.get("parents", ref.parents), offsets=offsets,
                                 name="LaFAN1")

    # ---------------------------------------------------------------- validation
    def _validate(self, path) -> dict:
        ins = {i.name: i for i in self._sess.get_inputs()}
        outs = {o.name: o for o in self._sess.get_outputs()}
        versions = [v for v, names in CONTRACTS.items() if set(ins) == set(names)]
        if not versions:
            raise ModelError(f"{path}: inputs {sorted(ins)}; the model contract expects {list(INPUTS)}"
                             f" (contract 2: and prev_rot)")
        missing = [o for o in OUTPUTS if o not in outs]
        if missing:
            raise ModelError(f"{path}: outputs {sorted(outs)} lack {missing}; the model contract expects "
                             f"{list(OUTPUTS)}")
        raw = self._sess.get_modelmeta().custom_metadata_map.get(META_KEY)
        if raw is None:
            raise ModelError(f"{path}: no '{META_KEY}' metadata (contract_version {SUPPORTED} expected); "
                             f"export the model with `python -m usdinbetween.train export`")
        try:
            meta = json.loads(raw)
        except ValueError:
            raise ModelError(f"{path}: the '{META_KEY}' metadata is not JSON") from None
        if not isinstance(meta, dict) or "contract_version" not in meta:
            raise ModelError(f"{path}: the '{META_KEY}' metadata has no contract_version "
                             f"(this runtime needs contract_version {SUPPORTED})")
        if meta["contract_version"] not in CONTRACTS:
            raise ModelError(f"{path}: model contract_version {meta['contract_version']!r}; this runtime supports "
                             f"contract_version {' and '.join(map(str, CONTRACTS))}: re-export the model or update usdinbetween")
        if meta["contract_version"] != versions[0]:
            raise ModelError(f"{path}: the metadata says contract_version {meta['contract_version']}, but the inputs "
                             f"are those of contract {versions[0]}")
        for k in ("skeleton", "context_frames", "max_transition", "hidden", "noise_dim"):
            if k not in meta:
                raise ModelError(f"{path}: the '{META_KEY}' metadata lacks '{k}' (model contract {SUPPORTED})")
        joints = meta["skeleton"].get("joints") if isinstance(meta["skeleton"], dict) else None
        if joints != lafan1().names:
            raise ModelError(f"{path}: the model's skeleton is not the 22-joint LaFAN1 skeleton this runtime drives")
        H, N = int(meta["hidden"]), int(meta["noise_dim"])
        expect = {"rot": (NJ, 4), "root": (3,), "prev_root": (3,), "contacts": (4,), "target_rot": (NJ, 4),
                  "target_root": (3,), "tta": (), "noise": (N,), "h": (H,), "c": (H,), "prev_rot": (NJ, 4)}
        expect = {k: v for k, v in expect.items() if k in ins}
        expect_out = {"next_rot": (NJ, 4), "next_root": (3,), "next_contacts": (4,), "h_out": (H,), "c_out": (H,)}
        for group, spec in ((ins, expect), (outs, expect_out)):
            for name, tail in spec.items():
                a = group[name]
                shp = list(a.shape)
                want = ["B"] + list(tail)
                ok = len(shp) == len(want) and all(
                    (isinstance(s, int) and s == w) for s, w in zip(shp[1:], tail))
                if ok and isinstance(shp[0], int) and shp[0] > 0:
                    raise ModelError(f"{path}: '{name}' has a fixed batch size {shp[0]}; export with a dynamic "
                                     f"batch axis (model contract {SUPPORTED})")
                if not ok or a.type != "tensor(float)":
                    raise ModelError(f"{path}: '{name}' is {a.type} {shp}; the model contract expects float32 "
                                     f"{['batch'] + list(tail)}")
        if int(meta["context_frames"]) < 1 or int(meta["max_transition"]) < 1:
            raise ModelError(f"{path}: metadata context_frames / max_transition must be positive")
        return meta

    # ---------------------------------------------------------------- binding
    def _bind(self, h: Handle) -> None:
        io = self._sess.io_binding()
        for name in self._inputs:
            a = getattr(h, name)
            io.bind_input(name, "cpu", 0, np.float32, list(a.shape), a.ctypes.data)
        for name, attr in zip(OUTPUTS, Handle._OUT):
            a = getattr(h, attr)
            io.bind_output(name, "cpu", 0, np.float32, list(a.shape), a.ctypes.data)
        h._io, h._owner = io, self

    def _run(self, h: Handle) -> None:
        if h._owner is not self:
            self._bind(h)
        self._sess.run_with_iobinding(h._io)
        # one cheap reduction catches NaN/inf in the pose outputs (a bad h or c shows there next step)
        if not math.isfinite(h.o_rot.sum() + h.o_root.sum()):
            raise ModelError(f"{self.path}: the model produced non-finite values; refusing to propagate them")

    def _new_handle(self, B: int, batched: bool) -> Handle:
        return Handle(B, self.hidden, self.noise_dim, batched)

    # ---------------------------------------------------------------- start
    def _check_n(self, n, B: int, stacklevel: int = 4) -> np.ndarray:
        n_arr = np.asarray(n)
        if n_arr.dtype.kind not in "iu" and not (n_arr.dtype.kind == "f" and np.all(n_arr == np.round(n_arr))):
            raise InputError(f"n_frames must be whole numbers of frames; got {n}")
        n_arr = np.broadcast_to(n_arr.astype(np.int64), (B,)).copy()
        if np.any(n_arr <= 0):
            raise InputError(f"n_frames must be at least 1 (got {n_arr.min()}): a transition needs frames to fill")
        lim = LONG_FACTOR * self.max_transition
        if np.any(n_arr > lim):
            warnings.warn(f"transition of {int(n_arr.max())} frames: the model was trained on transitions of up to "
                          f"{self.max_transition} frames; quality degrades well beyond that (> {lim})",
                          stacklevel=stacklevel)
        return n_arr

    def _noise(self, B: int, sigma, seed, noise) -> np.ndarray:
        if noise is not None:
            z = np.asarray(noise, dtype=np.float64)
            if z.shape == (self.noise_dim,):
                z = np.broadcast_to(z, (B, self.noise_dim))
            if z.shape != (B, self.noise_dim):
                raise InputError(f"noise: shape {z.shape}, expected ({B}, {self.noise_dim})")
            if not np.isfinite(z).all():
                raise InputError("noise: non-finite values")
            return z
        sigma = float(sigma)
        if not (math.isfinite(sigma) and sigma >= 0):
            raise InputError(f"sigma must be a finite number >= 0; got {sigma}")
        if sigma == 0:
            return np.zeros((B, self.noise_dim))
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        return sigma * rng.standard_normal((B, self.noise_dim))

    @_own_errors
    def start(self, context_rot, context_root, target_rot, target_root, n_frames: int, sigma: float = 0.0,
              seed=None, context_contacts=None, noise=None) -> Handle:
        """Warm the LSTM up on the context and return the handle of an ``n_frames`` transition.

        ``context_rot`` (P, 22, 4) / ``context_root`` (P, 3): the frames before the gap in
        world space (P >= 1; more than the model's context length: the last ones are
        used). ``target_rot`` (22, 4) / ``target_root`` (3,): the key after the gap, which
        is reached after ``n_frames`` steps (it is frame P + n_frames). ``sigma``/``seed``:
        the target noise ``sigma * N(0, I)`` drawn once (or ``noise`` (noise_dim,) given
        directly). ``context_contacts`` (P, 4): contact labels of the context; by default
        computed from the context's foot speeds with the training rule."""
        context_rot = np.asarray(context_rot, dtype=np.float64)
        context_root = np.asarray(context_root, dtype=np.float64)
        if context_rot.ndim != 3:
            raise InputError(f"context_rot: shape {context_rot.shape}, expected (P, {NJ}, 4)")
        cc = None if context_contacts is None else np.asarray(context_contacts, dtype=np.float64)[None]
        z = None if noise is None else np.asarray(noise, dtype=np.float64).reshape(1, -1)
        return self._start(context_rot[None], context_root[None], np.asarray(target_rot)[None],
                           np.asarray(target_root)[None], n_frames, sigma, seed, cc, z, batched=False)

    @_own_errors
    def start_batch(self, context_rot, context_root, target_rot, target_root, n_frames, sigma: float = 0.0,
                    seed=None, context_contacts=None, noise=None) -> Handle:
        """B transitions at once: ``context_rot`` (B, P, 22, 4), ``context_root`` (B, P, 3),
        ``target_rot`` (B, 22, 4), ``target_root`` (B, 3), ``n_frames`` an int or (B,),
        ``context_contacts`` (B, P, 4), ``noise`` (B, noise_dim). The noise of all rows is
        drawn from one generator seeded with ``seed``. Rows with different context lengths:
        start them one by one and :meth:`stack` the handles."""
        return self._start(context_rot, context_root, target_rot, target_root, n_frames, sigma, seed,
                           context_contacts, noise, batched=True)

    def _start(self, context_rot, context_root, target_rot, target_root, n_frames, sigma, seed,
               context_contacts, noise, batched: bool) -> Handle:
        crot = np.asarray(context_rot, dtype=np.float64)
        if crot.ndim != 4 or crot.shape[2:] != (NJ, 4):
            raise InputError(f"context_rot: shape {crot.shape[1:] if not batched else crot.shape}, expected "
                             f"{'(B, ' if batched else '('}P, {NJ}, 4)")
        B, P = crot.shape[:2]
        if P < 1:
            raise InputError("the context needs at least one frame before the transition")
        if B < 1:
            raise InputError("start_batch needs at least one transition")
        lead = "" if batched else "[0]"
        croot = check_points(context_root, "context_root" + lead, (B, P, 3))
        crot = check_quats(crot, "context_rot")
        trot = check_quats(_shape(target_rot, "target_rot", (B, NJ, 4)), "target_rot")
        troot = check_points(target_root, "target_root", (B, 3))
        n_arr = self._check_n(n_frames, B)
        if context_contacts is not None:
            cc = check_points(context_contacts, "context_contacts", (B, P, 4))
        else:
            lpos = np.broadcast_to(self.skeleton.offsets, (B, P, NJ, 3)).copy()
            lpos[:, :, 0] = croot
            cc = contacts_from_positions(global_positions(crot, lpos, self.skeleton.parents))
        z = self._noise(B, sigma, seed, noise)
        K = min(P, self.context_frames)
        crot, croot, cc = crot[:, P - K:], croot[:, P - K:], cc[:, P - K:]
        P = K
        # canonical frame of each row: its last context frame
        yaw, origin = canonical.frame_of(crot[:, -1, 0], croot[:, -1])
        crot, croot = canonical.to_canonical(crot, croot, yaw[:, None], origin[:, None])
        # The model's hemisphere rule (as in training): every joint's quaternion has w >= 0
        # at the last context frame, the context is continuous over time and the target lies
        # in the hemisphere nearest the last context frame. Outputs are given back with the
        # caller's own signs (``sign``), so they continue the caller's context.
        crot = quat.unroll(crot[:, ::-1], axis=1)[:, ::-1]
        sign = np.where(crot[:, -1, :, 0] < 0, -1.0, 1.0)
        crot = crot * sign[:, None, :, None]
        trot, troot = canonical.to_canonical(trot, troot, yaw, origin)
        trot = canonical.align_hemisphere(trot, crot[:, -1])

        h = self._new_handle(B, batched)
        h._set_frame(yaw, origin)
        h.sign[...] = sign
        h.target_rot[:], h.target_root[:] = trot, troot
        h.noise[:] = z
        for t in range(P - 1):   # teacher-forced warm-up; outputs discarded, state kept
            h.rot[:], h.root[:] = crot[:, t], croot[:, t]
            h.prev_root[:] = croot[:, max(t - 1, 0)]
            h.prev_rot[:] = crot[:, max(t - 1, 0)]
            h.contacts[:] = cc[:, t]
            h.tta[:] = P + n_arr - t
            self._run(h)
            np.copyto(h.h, h.o_h)
            np.copyto(h.c, h.o_c)
        h.rot[:], h.root[:] = crot[:, P - 1], croot[:, P - 1]
        h.prev_root[:] = croot[:, max(P - 2, 0)]
        h.prev_rot[:] = crot[:, max(P - 2, 0)]
        h.contacts[:] = cc[:, P - 1]
        h.tta[:] = n_arr + 1
        h.frames_left[:] = n_arr
        return h

    # ---------------------------------------------------------------- step
    def _advance(self, h: Handle, force: bool = False) -> None:
        left = h.frames_left
        if force:
            active = None
        elif h.rot.shape[0] == 1:
            if left[0] <= 0:
                raise StepError(f"the transition is finished: all {int(h.frames_done[0])} frames were generated; "
                                f"call set_target(handle, ..., n_frames=N) to go on, or start a new transition")
            active = None
        else:
            act = left > 0
            if not act.any():
                raise StepError(f"every transition of this batch is finished (frames done: {h.frames_done.tolist()}); "
                                f"call set_target(handle, ..., n_frames=N, index=i) to go on")
            active = None if act.all() else act
        self._run(h)
        if active is None:
            np.copyto(h.prev_root, h.root)
            np.copyto(h.prev_rot, h.rot)
            np.copyto(h.root, h.o_root)
            np.copyto(h.rot, h.o_rot)
            np.copyto(h.contacts, h.o_contacts)
            np.copyto(h.h, h.o_h)
            np.copyto(h.c, h.o_c)
            h.tta -= 1.0
            left -= 1
            h.frames_done += 1
        else:   # finished rows hold their last frame and state
            m1 = active[:, None]
            np.copyto(h.prev_root, h.root, where=m1)
            np.copyto(h.prev_rot, h.rot, where=active[:, None, None])
            np.copyto(h.root, h.o_root, where=m1)
            np.copyto(h.rot, h.o_rot, where=active[:, None, None])
            np.copyto(h.contacts, h.o_contacts, where=m1)
            np.copyto(h.h, h.o_h, where=m1)
            np.copyto(h.c, h.o_c, where=m1)
            h.tta -= active
            left -= active
            h.frames_done += active

    def step(self, h: Handle) -> Pose:
        """Generate the next frame and return it in world space. A batched handle steps
        all its unfinished rows in one onnxruntime call (finished rows hold their last
        frame) and returns a batched Pose. Raises StepError once the transition (every row)
        is finished."""
        self._advance(h)
        return h.pose

    def step_batch(self, h: Handle) -> Pose:
        """:meth:`step` for a batched handle (the same call)."""
        return self.step(h)

    def peek(self, h: Handle) -> Pose:
        """The frame the model would generate next, without advancing the handle; after the
        last frame this is the model's own prediction of the target key (what
        ``Inbetweener`` uses to measure and blend away the residual at the key)."""
        tmp = self.restore(self.save(h))
        self._advance(tmp, force=True)
        return tmp.pose

    def generate(self, h: Handle, n: int | None = None):
        """Step ``n`` frames (default: all that are left) and return world-space arrays
        ``rot`` (n, 22, 4), ``root`` (n, 3), ``contacts`` (n, 4), or (B, n, ...) for a
        batched handle."""
        if n is None:
            n = int(h.frames_left.max())
        B = h.batch
        rot = np.empty((B, n, NJ, 4))
        root = np.empty((B, n, 3))
        con = np.empty((B, n, 4))
        for i in range(n):
            self._advance(h)
            rot[:, i] = h.rot
            root[:, i] = h.root
            con[:, i] = h.contacts
        rot *= h.sign[:, None, :, None]
        rot, root = canonical.to_world(rot, root, h.yaw[:, None], h.origin[:, None])
        if not h.batched:
            return rot[0], root[0], con[0]
        return rot, root, con

    # ---------------------------------------------------------------- targets
    @_own_errors
    def set_target(self, h: Handle, target_rot=None, target_root=None, n_frames=None, index=None) -> None:
        """Change the target key and/or the number of frames left, mid-transition.

        ``target_rot`` (22, 4) / ``target_root`` (3,) in world space (None: keep);
        ``n_frames``: frames still to generate before the new target (None: keep the
        current count); the time-to-arrival restarts at ``n_frames + 1`` for the current
        input frame, exactly as if the transition had been started with this target. The
        noise drawn at the start is kept. For a batched handle ``index`` (int, slice or
        array; None: all rows) selects the rows, and the arguments carry those rows' shape
        ((k, 22, 4), (k, 3), (k,)) or broadcast."""
        try:
            rows = np.atleast_1d(np.arange(h.batch)[slice(None) if index is None else index])
        except (IndexError, TypeError, ValueError):
            raise InputError(f"set_target: index {index!r} does not select rows of a batch of {h.batch} "
                             f"(an int 0..{h.batch - 1}, a slice or an array of them)") from None
        k = len(rows)
        if k == 0:
            return
        yaw, origin = h.yaw[rows], h.origin[rows]
        if target_rot is not None:
            tr = np.broadcast_to(np.asarray(target_rot, dtype=np.float64), (k, NJ, 4)) if np.ndim(target_rot) == 2 \
                else _shape(target_rot, "target_rot", (k, NJ, 4))
            tr = check_quats(tr, "target_rot")
            tr = tr.copy()
            tr[:, 0] = quat.mul(quat.inv(yaw), tr[:, 0])
            tr = canonical.align_hemisphere(tr, h.rot[rows].astype(np.float64))
            h.target_rot[rows] = tr
        if target_root is not None:
            tp = np.broadcast_to(np.asarray(target_root, dtype=np.float64), (k, 3)) if np.ndim(target_root) == 1 \
                else np.asarray(target_root, dtype=np.float64)
            tp = check_points(tp, "target_root", (k, 3))
            h.target_root[rows] = canonical.points_to_canonical(tp, yaw, origin)
        if n_frames is not None:
            n_arr = self._check_n(n_frames, k, stacklevel=3)
            h.frames_left[rows] = n_arr
            h.tta[rows] = n_arr + 1

    # ---------------------------------------------------------------- state
    def save(self, h: Handle) -> dict:
        """A plain dict of numpy arrays holding the whole state (copyable, picklable)."""
        d = {k: getattr(h, k).copy() for k in Handle._IN}
        d.update(frames_left=h.frames_left.copy(), frames_done=h.frames_done.copy(), yaw=h.yaw.copy(),
                 origin=h.origin.copy(), sign=h.sign.copy(), batched=np.array(h.batched),
                 contract_version=np.array(self.contract), hidden=np.array(self.hidden))
        return d

    def restore(self, state: dict) -> Handle:
        """A new handle from :meth:`save`'s dict (the dict is copied, not shared). The
        state is validated: shapes, finite values, unit yaw quaternions (the canonical
        frame of each row), whole non-negative frame counts and signs of +-1."""
        if not isinstance(state, dict):
            raise InputError(f"saved state must be the dict returned by Stepper.save, not {type(state).__name__}")
        try:
            return self._restore(state)
        except KeyError as e:
            raise InputError(f"saved state lacks {e}; pass the dict returned by Stepper.save") from None
        except InputError:
            raise
        except (TypeError, ValueError, OverflowError, IndexError) as e:  # strings, objects, ragged arrays, ...
            raise InputError(f"saved state is malformed ({' '.join(str(e).split())[:120]}); "
                             "pass the dict returned by Stepper.save") from None

    def _restore(self, state: dict) -> Handle:
        if int(state["contract_version"]) != self.contract:
            raise InputError(f"saved state has contract_version {int(state['contract_version'])}, "
                             f"this model {self.contract}")
        if int(state["hidden"]) != self.hidden:
            raise InputError(f"saved state comes from a model with state width {int(state['hidden'])} (metadata "
                             f"'hidden'); this model has {self.hidden}")
        B = int(np.asarray(state["rot"]).shape[0])
        h = self._new_handle(B, bool(state["batched"]))
        for k in Handle._IN + ("frames_left", "frames_done", "yaw", "origin", "sign"):
            dst = getattr(h, k)
            if k == "prev_rot" and k not in state and self.contract == 1:
                continue            # a contract-1 state saved before prev_rot existed; unused by the model
            v = np.asarray(state[k])
            if v.shape != dst.shape:
                raise InputError(f"saved state: '{k}' has shape {v.shape}, expected {dst.shape}")
            if v.dtype.kind not in "biuf":
                raise InputError(f"saved state: '{k}' holds {v.dtype} values, not numbers")
            if not np.isfinite(v).all():
                raise InputError(f"saved state: '{k}' has non-finite values")
            dst[...] = v
        n = np.linalg.norm(h.yaw, axis=-1)
        if (np.abs(n - 1.0) >= UNIT_TOL).any():
            raise InputError(f"saved state: 'yaw' is not a unit quaternion (|q| = {n[np.argmax(np.abs(n - 1.0))]:.6g})")
        if (np.abs(h.yaw[:, 1]) > 1e-6).any() or (np.abs(h.yaw[:, 3]) > 1e-6).any():
            raise InputError("saved state: 'yaw' is not a rotation about the vertical (Y) axis")
        if (h.frames_left < 0).any() or (h.frames_done < 0).any():
            raise InputError("saved state: negative frame counts")
        if not np.isin(h.sign, (-1.0, 1.0)).all():
            raise InputError("saved state: 'sign' must hold +1 or -1 per joint")
        h._set_frame(h.yaw / n[:, None], h.origin.copy())
        return h

    def stack(self, handles) -> Handle:
        """One batched handle from several (single or batched) handles: the rows keep
        their own state, target, time-to-arrival, noise and canonical frame."""
        handles = list(handles)
        if not handles:
            raise InputError("stack needs at least one handle")
        states = [self.save(x) for x in handles]
        d = {k: np.concatenate([s[k] for s in states], axis=0) for k in Handle._IN + (
            "frames_left", "frames_done", "yaw", "origin", "sign")}
        d.update(batched=np.array(True), contract_version=np.array(self.contract), hidden=np.array(self.hidden))
        return self.restore(d)

    def empty_batch(self, capacity: int) -> Handle:
        """A batched handle of ``capacity`` idle rows (finished, identity pose at the origin),
        to :meth:`assign` transitions to as characters need them: an engine keeps one such
        handle and steps it once per tick, whatever each row is doing."""
        B = int(capacity)
        if B < 1:
            raise InputError(f"capacity must be at least 1 (got {capacity})")
        h = self._new_handle(B, batched=True)
        h.rot[..., 0] = 1.0
        h.target_rot[..., 0] = 1.0
        return h

    def assign(self, batch: Handle, index: int, h: Handle) -> None:
        """Copy a single transition's state (from :meth:`start` or :meth:`restore`) into row
        ``index`` of a batched handle, in place (the batch keeps its buffers and binding)."""
        if not batch.batched or h.batch != 1:
            raise InputError("assign copies a single handle into a row of a batched handle")
        i = int(index)
        if not -batch.batch <= i < batch.batch:
            raise InputError(f"row {index} is outside the batch of {batch.batch}")
        for k in Handle._IN + ("frames_left", "frames_done", "sign"):
            getattr(batch, k)[i] = getattr(h, k)[0]
        yaw, origin = batch.yaw.copy(), batch.origin.copy()
        yaw[i], origin[i] = h.yaw[0], h.origin[0]
        batch._set_frame(yaw, origin)

    def extract(self, batch: Handle, index: int) -> Handle:
        """Row ``index`` of a batched handle as a new single handle (a copy)."""
        if not isinstance(batch, Handle):
            raise InputError(f"extract needs a Handle, not {type(batch).__name__}")
        try:
            i = int(index)
        except (TypeError, ValueError):
            raise InputError(f"row {index!r} is not an integer") from None
        if not -batch.batch <= i < batch.batch:
            raise InputError(f"row {index} is outside the batch of {batch.batch}")
        i %= batch.batch
        s = self.save(batch)
        d = {k: (v[i:i + 1] if v.ndim else v) for k, v in s.items()}
        d["batched"] = np.array(False)
        return self.restore(d)

    def unstack(self, h: Handle) -> list:
        """Single handles, one per row of a batched handle."""
        return [self.extract(h, i) for i in range(h.batch)]


class BatchStepper(Stepper):
    """A :class:`Stepper` whose ``start`` is :meth:`Stepper.start_batch`: B characters, each
    with its own state, target, time-to-arrival and noise, stepped in one onnxruntime call
    per frame; ``step`` returns a batched :class:`Pose` (B, ...)."""

    def start(self, context_rot, context_root, target_rot, target_root, n_frames, sigma: float = 0.0,
              seed=None, context_contacts=None, noise=None) -> Handle:
        return self.start_batch(context_rot, context_root, target_rot, target_root, n_frames, sigma, seed,
                                context_contacts, noise)
