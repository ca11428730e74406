"""Training: ``python -m usdinbetween.train train --data DIR --split bandai --run RUN_DIR``.

The paper's recipe (method.md §5-§6): L1 losses on local quaternions, root position,
FK global positions and contacts, LSGAN with a 2-frame and a 10-frame sliding critic,
loss scales measured at initialisation then weights 1 / 1 / 0.5 / 0.1 / 0.1, AMSGrad
(lr 1e-3, betas 0.5 / 0.9), batch 32, transition curriculum 5 -> 30 over 3 epochs,
mirroring with probability 0.5. A run directory holds config.json, checkpoint.pt
(written every few minutes, atomically; a run resumes exactly from it), metrics.jsonl,
curves.png and the git revision. Multi-process with torchrun (gloo on CPU, NCCL on GPU).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from usdinbetween.interchange import fileio, quat
from usdinbetween.interchange.errors import InputError
from usdinbetween.interchange.features import foot_contacts
from usdinbetween.interchange.kinematics import fk
from usdinbetween.interchange.progress import Progress
from usdinbetween.interchange.skeleton import lafan1

from .metrics import FEET
from .splits import SPLITS
from .model import (FEATURE_LAYOUT_VERSION, MIRROR_CONTACTS, MIRROR_POS_SIGN, MIRROR_QUAT_SIGN, NJ, Critics, Generator,
                    ModelConfig, critic_features, interp_step, mirror_joints, quat_mul, param_count, torch_fk, velocity_step)

@dataclass
class TrainConfig:
    data: str = ""
    split: str = "bandai"
    run: str = ""
    cache: str = ""
    batch: int = 32
    lr: float = 1e-3
    lr_decay_it: int = 0               # > 0: from this iteration on, lr x lr_decay (fine-tuning; not in the paper)
    lr_decay: float = 0.1
    betas: tuple = (0.5, 0.9)
    iterations: int = 200000
    minutes: float = 0.0               # stop after this wall time (0: no limit)
    n_past: int = 10
    past_min: int = 10                 # < 10: random context length in [past_min, 10] (documented deviation)
    past_random_p: float = 0.5         # probability of a random context length when past_min < 10
    trans_min: int = 5
    trans_max: int = 30
    window: int = 50                   # training window length (LaFAN1's 50); longer ones hold transitions beyond 39 frames (not in the paper)
    curriculum_epochs: float = 3.0
    w_quat: float = 1.0
    w_root: float = 1.0
    w_pos: float = 0.5
    w_contact: float = 0.1
    w_adv: float = 0.1
    w_foot_speed: float = 0.0          # > 0: L1 between the feet's mean speed relative to the root over the transition and the capture's (not in the paper)
    adversarial: bool = True
    mirror: bool = True
    sigma: float = 0.5                 # target noise std (sampled once per transition)
    bf16: bool = False                 # bfloat16 autocast for the matrix products (AMX on recent x86 CPUs)
    balance: float = 0.0               # 0: windows uniformly; 1: each data set (top-level folder) equally often (not in the paper)
    inplace_p: float = 0.0             # share of training windows with the horizontal root motion removed (not in the paper)
    timewarp_p: float = 0.0            # share of batches played back at another speed (not in the paper)
    timewarp_max: float = 1.33         # speeds drawn log-uniformly in [1 / max, max]
    posture_p: float = 0.0             # share of training windows whose upper-body joints get a constant random turn (not in the paper)
    posture_deg: float = 10.0          # the turn's largest angle, degrees (drawn uniformly, random axis, per window and joint)
    reverse_p: float = 0.0             # share of training windows played backwards (not in the paper)
    ckpt_minutes: float = 3.0
    keep_at: str = ""                  # comma-separated iterations whose checkpoints are kept as checkpoint-<it>.pt
    log_every: int = 50
    seed: int = 0
    device: str = "auto"
    threads: int = 0
    model: dict = field(default_factory=lambda: ModelConfig().to_dict())

    @classmethod
    def from_dict(cls, d):
        known = {f.name for f in fields(cls)}
        d = {k: v for k, v in d.items() if k in known}
        if "betas" in d:
            d["betas"] = tuple(d["betas"])
        return cls(**d)


# ----------------------------------------------------------------------- data

def mirror_batch(rot, root, contacts, swap):
    """Reflect across the window's XY plane (z -> -z) and swap left and right. LaFAN1's
    offsets are symmetric under a local z flip, so the result is a valid motion."""
    rot = rot[:, :, swap] * rot.new_tensor(MIRROR_QUAT_SIGN)
    root = root * root.new_tensor(MIRROR_POS_SIGN)
    contacts = contacts[..., list(MIRROR_CONTACTS)]
    return rot, root, contacts


def time_warp(a, x):
    """Frames of ``a`` (B, W, ...) at fractional positions ``x`` (n,), linearly between the two
    frames around each (quaternions: normalise afterwards; windows are sign-continuous, so
    neighbouring frames lie in one hemisphere)."""
    i0 = np.minimum(np.floor(x).astype(np.int64), a.shape[1] - 2)
    w = torch.as_tensor(x - i0, dtype=a.dtype, device=a.device).reshape((1, -1) + (1,) * (a.dim() - 2))
    return a[:, i0] * (1 - w) + a[:, i0 + 1] * w


def upper_body_joints() -> list:
    """LaFAN1 joints above the hips that do not belong to a leg: the spine, neck, head and arms."""
    return [i for i, n in enumerate(lafan1().names) if i > 0 and not any(k in n for k in ("Leg", "Foot", "Toe"))]


def posture_jitter(rot, sel, joints, max_deg: float, gen: torch.Generator | None = None):
    """Another actor's posture on the same motion: each selected window (``sel`` (B,) bool) gets,
    on each of ``joints``, one random rotation (uniform angle up to ``max_deg``, random axis)
    premultiplied onto the joint's local rotation on every frame. The turn is constant over
    the window, so timing, contacts (the legs are not touched) and hemisphere continuity are
    kept. ``rot`` (B, T, J, 4) -> the same shape."""
    B = rot.shape[0]
    axis = torch.randn(B, len(joints), 3, generator=gen, device=rot.device, dtype=rot.dtype)
    axis = axis / axis.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    half = torch.rand(B, len(joints), 1, generator=gen, device=rot.device, dtype=rot.dtype) * (math.radians(max_deg) / 2)
    d = torch.cat([torch.cos(half), torch.sin(half) * axis], dim=-1)
    d = torch.where(sel[:, None, None], d, d.new_tensor((1.0, 0.0, 0.0, 0.0)))
    out = rot.clone()
    out[:, :, joints] = quat_mul(d[:, None], rot[:, :, joints])
    return out


def feet_speed(gpos):
    """(B, n, J, 3) global positions -> (B, 2): each foot's mean horizontal speed relative to
    the root over the frames (cm per frame), as the benchmark's feet speed (metrics.FEET)."""
    rel = gpos[:, :, list(FEET)] - gpos[:, :, :1]
    d = torch.diff(rel[..., [0, 2]], dim=1)
    return torch.sqrt((d * d).sum(-1) + 1e-8).mean(1)


def in_place(rot, root, offsets, parents):
    """Windows with the horizontal root motion removed (root X/Z held at 0, the centre of a
    canonical window), as game locomotion clips usually come; contacts are recomputed from
    the in-place motion (a stance foot now slides back with the ground, as it does in the
    clip). numpy, (N, W, ...) -> root (N, W, 3), contacts (N, W, 4)."""
    root = np.array(root, dtype=np.float32, copy=True)
    root[..., 0] = 0.0
    root[..., 2] = 0.0
    contacts = np.empty(root.shape[:-1] + (4,), np.float32)
    for a in range(0, len(root), 1024):                  # bounded memory on large window sets
        lpos = np.broadcast_to(np.asarray(offsets, np.float32), rot[a:a + 1024].shape[:-1] + (3,)).copy()
        lpos[..., 0, :] = root[a:a + 1024]
        _, gpos = fk(rot[a:a + 1024], lpos, parents)
        contacts[a:a + 1024] = foot_contacts(gpos)
    return root, contacts


def balance_weights(files, balance: float) -> np.ndarray:
    """Sampling probabilities of windows whose data sets (the first folder of each file's
    path under the data folder) are weighted by count**-balance: 0 keeps every window
    equally likely, 1 makes every data set equally likely."""
    sets = [Path(f).parts[0] if len(Path(f).parts) > 1 else "" for f in files]
    _, inv, counts = np.unique(sets, return_inverse=True, return_counts=True)
    w = counts[inv].astype(np.float64) ** -float(balance)
    return w / w.sum()


def hemisphere_rule(rot, last_ctx: int, target: int):
    """The model's quaternion-sign convention, shared with the runtime stepper: each joint
    has w >= 0 at the last context frame (windows are already continuous over time), and
    the target lies in the hemisphere nearest that frame. q and -q are the same rotation,
    but the model takes raw quaternions and linear differences, so the sign must not depend
    on where a clip happened to start."""
    sign = torch.where(rot[:, last_ctx - 1, :, :1] < 0, -1.0, 1.0)
    rot = rot * sign[:, None]
    tgt = rot[:, target]
    flip = torch.where((tgt * rot[:, last_ctx - 1]).sum(-1, keepdim=True) < 0, -1.0, 1.0)
    rot = rot.clone()
    rot[:, target] = tgt * flip
    return rot


def compute_stats(rot, root, contacts, max_offset: int = 30, delta_interp: bool = False,
                  delta_base: str = "linear", base_decay: float = 0.75) -> dict:
    """Mean / std of the generator's input and output features on training windows. With
    ``delta_interp`` the output statistics are those of the correction to the base step
    (next frame minus the step from the current frame toward a target 1..max_offset ahead;
    with ``delta_base="velocity"`` the step also carries on the current velocity)."""
    N, W = rot.shape[:2]
    q = rot.reshape(N, W, NJ * 4)
    vel = np.concatenate([np.zeros_like(root[:, :1]), root[:, 1:] - root[:, :-1]], axis=1)
    state = np.concatenate([contacts, q, vel], axis=-1).reshape(-1, 4 + NJ * 4 + 3)
    rng = np.random.default_rng(0)
    n = min(N, 4000)
    idx = rng.choice(N, n, replace=False)
    t0 = rng.integers(0, W - 1, n)
    k = rng.integers(1, max_offset + 1, n)
    t1 = np.minimum(t0 + k, W - 1)
    off = np.concatenate([root[idx, t1] - root[idx, t0], q[idx, t1] - q[idx, t0]], axis=-1)
    tgt = q[idx, t1]
    out = np.concatenate([q[:, 1:] - q[:, :-1], root[:, 1:] - root[:, :-1]], axis=-1).reshape(-1, NJ * 4 + 3)
    if delta_interp:
        t0 = np.clip(t0, 1 if delta_base == "velocity" else 0, W - 2)
        t1 = np.maximum(t1, t0 + 1)
        # the base step of the model itself (model.interp_step / model.velocity_step), float64
        T = lambda x: torch.from_numpy(np.ascontiguousarray(x, dtype=np.float64))
        cur, cur_r, tq, tr = T(rot[idx, t0]), T(root[idx, t0]), T(rot[idx, t1]), T(root[idx, t1])
        tta = T(t1 - t0)
        if delta_base == "velocity":
            ref_q, ref_r = velocity_step(cur, T(rot[idx, t0 - 1]), cur_r, T(root[idx, t0 - 1]), tq, tr, tta, base_decay)
        else:
            ref_q, ref_r = interp_step(cur, cur_r, tq, tr, tta)
        ref_q, ref_r = ref_q.numpy(), ref_r.numpy()
        ref_q *= np.where(quat.dot(ref_q, rot[idx, t0 + 1])[..., None] < 0, -1.0, 1.0)
        out = np.concatenate([(rot[idx, t0 + 1] - ref_q).reshape(n, NJ * 4), root[idx, t0 + 1] - ref_r], axis=-1)

    def ms(x, floor):
        return x.mean(0).astype(np.float32), np.maximum(x.std(0), floor).astype(np.float32)

    s = {}
    for name, x, floor in (("state", state, 1e-2), ("offset", off, 1e-2), ("target", tgt, 1e-2), ("out", out, 1e-3)):
        s[f"{name}_mean"], s[f"{name}_std"] = ms(x, floor)
    s["out_mean"][:] = 0.0  # residual outputs: keep zero mean so an untrained step stays put
    return s


# ---------------------------------------------------------------- checkpoints

def save_checkpoint(path: Path, state: dict) -> None:
    from usdinbetween.interchange.fileio import atomic_path
    with atomic_path(path, suffix=".tmp") as tmp:   # a failed save leaves no temporary file
        torch.save(state, tmp)


def load_checkpoint(path, map_location="cpu") -> dict:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found")
    try:
        ck = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as e:
        raise InputError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ck, dict) or "generator" not in ck or "config" not in ck:
        raise InputError(f"{path}: not a usdinbetween checkpoint (no generator/config)")
    if ck.get("feature_layout") != FEATURE_LAYOUT_VERSION:
        raise InputError(f"{path}: checkpoint has feature layout {ck.get('feature_layout')}, this code expects {FEATURE_LAYOUT_VERSION}")
    return ck


def git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                              capture_output=True, text=True, timeout=5).stdout.strip()
    except Exception:
        return "unknown"


def plot_curves(metrics_path: Path, png: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [json.loads(l) for l in metrics_path.read_text().splitlines() if l.strip()]
    if not rows:
        return
    keys = [k for k in ("quat", "root", "pos", "contact", "gen", "disc") if k in rows[0]]
    fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 3))
    it = [r["it"] for r in rows]
    for ax, k in zip(np.atleast_1d(axes), keys):
        ax.plot(it, [r[k] for r in rows], lw=0.8)
        ax.set_title(k)
        ax.set_xlabel("iteration")
        if k in ("quat", "root", "pos", "contact"):
            ax.set_yscale("log")
    fig.tight_layout()
    tmp = png.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=80)
    plt.close(fig)
    os.replace(tmp, png)


# ----------------------------------------------------------------------- loop

class Trainer:
    def __init__(self, cfg: TrainConfig):
        self.cfg = cfg
        self.distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
        if self.distributed and not dist.is_initialized():
            dist.init_process_group("nccl" if torch.cuda.is_available() and cfg.device != "cpu" else "gloo")
        self.rank = dist.get_rank() if self.distributed else 0
        self.world = dist.get_world_size() if self.distributed else 1
        if cfg.device == "auto":
            dev = f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}" if torch.cuda.is_available() else "cpu"
        else:
            dev = cfg.device
        self.device = torch.device(dev)
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        self.run = Path(cfg.run)
        self.skel = lafan1()
        self.swap = mirror_joints()
        self.upper = upper_body_joints()
        self.run_avg = {}            # running means of the logged losses (kept in checkpoints)

    def log(self, *a):
        if self.rank == 0:
            print(*a, file=sys.stderr, flush=True)

    def load_data(self, windows=None):
        if windows is None:
            from .data import load_windows
            windows = load_windows(self.cfg.data, split=self.cfg.split, part="train",
                                   cache_dir=self.cfg.cache or None, progress=self.rank == 0, window=self.cfg.window)
        rot = np.asarray(windows.rot, np.float32)
        root = np.asarray(windows.root, np.float32)
        con = np.asarray(windows.contacts, np.float32)
        skipped = list(getattr(windows, "skipped", []) or [])
        if skipped and self.rank == 0:
            self.log(f"{len(skipped)} clips shorter than {rot.shape[1] if rot.ndim > 1 else 'one'}-frame windows "
                     f"skipped: {', '.join(skipped[:5])}{' ...' if len(skipped) > 5 else ''}")
        if len(rot) == 0:
            raise InputError(f"{self.cfg.data}: no training windows")
        self.np_data = (rot, root, con)
        self.data = tuple(torch.from_numpy(x).to(self.device) for x in (rot, root, con))
        self.inplace_data = None
        if self.cfg.inplace_p > 0:
            ip_root, ip_con = in_place(rot, root, self.skel.offsets, self.skel.parents)
            self.inplace_data = tuple(torch.from_numpy(x).to(self.device) for x in (ip_root, ip_con))
        need = self.cfg.n_past + self.cfg.trans_max + 1
        if rot.shape[1] < need:
            raise InputError(f"{self.cfg.data}: training windows of {rot.shape[1]} frames cannot hold {self.cfg.n_past} "
                             f"past frames, a {self.cfg.trans_max}-frame transition and the target ({need} frames); "
                             f"give --window {need} or more")
        self.n_windows = len(rot)
        self.window_p = None
        if self.cfg.balance > 0 and getattr(windows, "files", None):
            self.window_p = balance_weights(windows.files, self.cfg.balance)

    def build(self, stats=None):
        cfg = self.cfg
        mcfg = ModelConfig.from_dict(cfg.model)
        torch.manual_seed(cfg.seed)          # the same initial weights on every rank and every run
        if stats is None:
            stats = compute_stats(*self.np_data, max_offset=cfg.trans_max, delta_interp=mcfg.delta_interp,
                                  delta_base=mcfg.delta_base, base_decay=mcfg.base_decay)
        self.gen = Generator(mcfg, self.skel.offsets, self.skel.parents, stats).to(self.device)
        self.critics = Critics(129, (2, 10)).to(self.device)
        self.opt_g = torch.optim.Adam(self.gen.parameters(), lr=cfg.lr, betas=tuple(cfg.betas), amsgrad=True)
        self.opt_d = torch.optim.Adam(self.critics.parameters(), lr=cfg.lr, betas=tuple(cfg.betas), amsgrad=True)
        self.gen_ddp, self.crit_ddp = self.gen, self.critics
        if self.distributed:
            from torch.nn.parallel import DistributedDataParallel as DDP
            ids = [self.device.index] if self.device.type == "cuda" else None
            self.gen_ddp = DDP(self.gen, device_ids=ids)
            self.crit_ddp = DDP(self.critics, device_ids=ids)
        self.it = 0
        self.loss_scale = None
        self.crit_scale = None
        self.elapsed = 0.0
        self.rng = np.random.default_rng(cfg.seed + 1000 * self.rank)
        torch.manual_seed(cfg.seed + 1000 * self.rank)

    def state(self) -> dict:
        return {"generator": self.gen.state_dict(), "critics": self.critics.state_dict(),
                "opt_g": self.opt_g.state_dict(), "opt_d": self.opt_d.state_dict(), "it": self.it,
                "config": asdict(self.cfg), "loss_scale": self.loss_scale, "crit_scale": self.crit_scale,
                "elapsed": self.elapsed, "rng": self.rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
                "feature_layout": FEATURE_LAYOUT_VERSION, "git": git_revision(),
                "model_config": self.gen.cfg.to_dict(), "n_windows": self.n_windows,
                "run_avg": dict(self.run_avg)}

    def restore(self, ck: dict, weights_only: bool = False) -> None:
        self.gen.load_state_dict(ck["generator"])
        if weights_only:
            return
        self.critics.load_state_dict(ck["critics"])
        self.opt_g.load_state_dict(ck["opt_g"])
        self.opt_d.load_state_dict(ck["opt_d"])
        self.it = ck["it"]
        self.loss_scale = ck["loss_scale"]
        self.crit_scale = ck["crit_scale"]
        self.elapsed = ck.get("elapsed", 0.0)
        self.rng.bit_generator.state = ck["rng"]
        torch.set_rng_state(ck["torch_rng"])
        self.run_avg = dict(ck.get("run_avg", {}))   # the logged running means go on where they were

    def init_weights(self, path) -> None:
        """Start from another run's generator weights (a checkpoint, or an exported ONNX
        model such as the shipped one), with a fresh optimiser. The input normalisation
        comes with the weights (the encoders were trained on it); with ``delta_interp``
        the output layer is zeroed and the output statistics are this run's, so training
        starts from exact interpolation with the pretrained features."""
        src_cfg = None
        if str(path).endswith(".onnx"):
            from .onnx_weights import generator_from_onnx
            g, _ = generator_from_onnx(path)
            sd = g.state_dict()
            src_cfg = g.cfg
        else:
            ck = load_checkpoint(path)
            sd = ck["generator"]
            src_cfg = ModelConfig.from_dict(ck.get("model_config") or ck["config"]["model"])
        if src_cfg.hidden != self.gen.cfg.hidden:
            raise InputError(f"{path}: LSTM width {src_cfg.hidden}, this run's is {self.gen.cfg.hidden} (give --hidden {src_cfg.hidden})")
        own_out = {k: self.gen.state_dict()[k].clone() for k in ("out_mean", "out_std")}
        self.gen.load_state_dict(sd)
        new_base = self.gen.cfg.delta_interp and (not src_cfg.delta_interp or src_cfg.delta_base != self.gen.cfg.delta_base
                                                  or src_cfg.base_decay != self.gen.cfg.base_decay)
        if new_base:
            self.gen.zero_last_layer()
            self.gen.set_stats(own_out)
        self.log(f"initialised generator weights from {path} (fresh optimiser"
                 + (", output layer zeroed: starts as its base step)" if new_base else ")"))

    # ------------------------------------------------------------- one batch
    def current_lr(self) -> float:
        cfg = self.cfg
        return cfg.lr * (cfg.lr_decay if cfg.lr_decay_it > 0 and self.it >= cfg.lr_decay_it else 1.0)

    def apply_lr(self) -> None:
        lr = self.current_lr()
        for opt in (self.opt_g, self.opt_d):
            for g in opt.param_groups:
                g["lr"] = lr

    def curriculum_max(self) -> int:
        cfg = self.cfg
        its_per_epoch = max(1, self.n_windows // (cfg.batch * self.world))
        frac = min(1.0, self.it / max(1.0, cfg.curriculum_epochs * its_per_epoch))
        return int(round(cfg.trans_min + frac * (cfg.trans_max - cfg.trans_min)))

    def sample(self):
        cfg = self.cfg
        rot, root, con = self.data
        W = rot.shape[1]
        L = int(self.rng.integers(cfg.trans_min, self.curriculum_max() + 1))
        n_past = cfg.n_past
        if cfg.past_min < cfg.n_past and self.rng.random() < cfg.past_random_p:
            n_past = int(self.rng.integers(cfg.past_min, cfg.n_past + 1))
        span = n_past + L + 1
        speed = 1.0
        if cfg.timewarp_p > 0 and self.rng.random() < cfg.timewarp_p:
            speed = float(np.exp(self.rng.uniform(-1.0, 1.0) * np.log(cfg.timewarp_max)))
            speed = min(speed, (W - 1) / (span - 1))          # the warped span must fit the window
        start = float(self.rng.uniform(0.0, max(0.0, (W - 1) - (span - 1) * speed))) if speed != 1.0 else \
            int(self.rng.integers(0, W - span + 1))
        if self.window_p is None:
            idx = torch.from_numpy(self.rng.integers(0, self.n_windows, cfg.batch)).to(self.device)
        else:
            idx = torch.from_numpy(self.rng.choice(self.n_windows, cfg.batch, p=self.window_p)).to(self.device)
        take = (lambda a: a[idx, start:start + span]) if speed == 1.0 else \
            (lambda a: time_warp(a[idx], start + speed * np.arange(span)))
        r, p, c = take(rot), take(root), take(con)
        if self.inplace_data is not None:
            sel = torch.from_numpy(self.rng.random(cfg.batch) < cfg.inplace_p).to(self.device)
            ip_root, ip_con = self.inplace_data
            p = torch.where(sel[:, None, None], take(ip_root), p)
            c = torch.where(sel[:, None, None], take(ip_con), c)
        if cfg.posture_p > 0:
            sel = torch.from_numpy(self.rng.random(cfg.batch) < cfg.posture_p).to(self.device)
            r = posture_jitter(r, sel, self.upper, cfg.posture_deg,
                               torch.Generator(device=self.device).manual_seed(int(self.rng.integers(2 ** 62))))
        if speed != 1.0:
            r = r / r.norm(dim=-1, keepdim=True).clamp_min(1e-8)
            c = (c >= 0.5).to(c.dtype)
        if cfg.reverse_p > 0:
            sel = torch.from_numpy(self.rng.random(cfg.batch) < cfg.reverse_p).to(self.device)
            r, p, c = (torch.where(sel.reshape((-1,) + (1,) * (x.dim() - 1)), x.flip(1), x) for x in (r, p, c))
        if cfg.mirror and self.rng.random() < 0.5:
            r, p, c = mirror_batch(r, p, c, self.swap)
        return hemisphere_rule(r, n_past, n_past + L), p, c, n_past, L

    def losses(self, r, p, c, n_past, L):
        cfg = self.cfg
        B = r.shape[0]
        noise = None
        if self.gen.cfg.use_noise and cfg.sigma > 0:
            noise = cfg.sigma * torch.randn(B, 2 * self.gen.cfg.emb, device=self.device)
        target_index = n_past + L
        with self.autocast():
            q, q_raw, rr, cc = self.gen_ddp(r, p, c, n_past, L, target_index, noise)
        q, q_raw, rr, cc = q.float(), q_raw.float(), rr.float(), cc.float()
        gt_q, gt_r, gt_c = r[:, n_past:n_past + L], p[:, n_past:n_past + L], c[:, n_past:n_past + L]
        off = self.gen.offsets
        _, gpos = torch_fk(q, rr, off, self.gen.parents)
        _, gt_gpos = torch_fk(gt_q, gt_r, off, self.gen.parents)
        # the ground truth may carry either hemisphere; compare with the nearer sign
        sign = torch.where((q_raw * gt_q).sum(-1, keepdim=True) < 0, -1.0, 1.0)
        terms = {
            "quat": (q_raw - sign * gt_q).abs().sum(dim=(-1, -2)).mean(),
            "root": (rr - gt_r).abs().sum(-1).mean(),
            "pos": (gpos - gt_gpos).abs().sum(dim=(-1, -2)).mean(),
            "contact": (cc - gt_c).abs().sum(-1).mean(),
        }
        ctx_pos = None   # the context's positions: the critics' input, and the feet's start for their speed
        if cfg.adversarial or cfg.w_foot_speed > 0:
            _, ctx_pos = torch_fk(r[:, :n_past], p[:, :n_past], off, self.gen.parents)
        if cfg.w_foot_speed > 0:
            last = ctx_pos[:, -1:]
            terms["foot_speed"] = (feet_speed(torch.cat([last, gpos], 1)) - feet_speed(torch.cat([last, gt_gpos], 1))
                                   ).abs().sum(-1).mean()
        if cfg.adversarial:
            _, tgt_pos = torch_fk(r[:, target_index:target_index + 1], p[:, target_index:target_index + 1], off, self.gen.parents)
            fake_seq = torch.cat([ctx_pos, gpos, tgt_pos], dim=1)
            real_seq = torch.cat([ctx_pos, gt_gpos, tgt_pos], dim=1)
            return terms, fake_seq, real_seq
        return terms, None, None

    def autocast(self):
        """bfloat16 autocast of the matrix products when ``bf16`` is set (the weights, the
        losses, FK and every addition of a residual stay float32)."""
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.cfg.bf16)

    def critic_inputs(self, seq):
        x = critic_features(seq)
        return x / self.crit_scale if self.crit_scale is not None else x

    def train_step(self):
        cfg = self.cfg
        r, p, c, n_past, L = self.sample()
        terms, fake, real = self.losses(r, p, c, n_past, L)
        if self.loss_scale is None:
            return terms, fake, real
        total = (cfg.w_quat * terms["quat"] * self.loss_scale["quat"] + cfg.w_root * terms["root"] * self.loss_scale["root"]
                 + cfg.w_pos * terms["pos"] * self.loss_scale["pos"] + cfg.w_contact * terms["contact"] * self.loss_scale["contact"])
        if "foot_speed" in terms:
            total = total + cfg.w_foot_speed * terms["foot_speed"] * self.loss_scale.get("foot_speed", 1.0)
        log = {k: float(v.detach()) for k, v in terms.items()}
        if cfg.adversarial:
            # the generator's adversarial term goes through the plain module: critic
            # gradients from this pass are discarded before the critic step
            with self.autocast():
                fake_scores = self.critics(self.critic_inputs(fake)).float()
            gen_adv = 0.5 * ((fake_scores - 1.0) ** 2).mean(1).sum()
            total = total + cfg.w_adv * gen_adv * self.loss_scale.get("gen", 1.0)
            log["gen"] = float(gen_adv.detach())
        self.opt_g.zero_grad(set_to_none=True)
        total.backward()
        self.opt_g.step()
        if cfg.adversarial:
            B = fake.shape[0]
            with self.autocast():
                scores = self.crit_ddp(self.critic_inputs(torch.cat([real, fake.detach()], dim=0))).float()
            disc = (0.5 * ((scores[:, :B] - 1.0) ** 2).mean(1) + 0.5 * (scores[:, B:] ** 2).mean(1)).sum()
            self.opt_d.zero_grad(set_to_none=True)
            disc.backward()
            self.opt_d.step()
            log["disc"] = float(disc.detach())
        log["total"] = float(total.detach())
        return log, None, None

    def calibrate_scales(self, n: int = 8) -> None:
        """Loss scales from the untrained network (method.md §5): each loss divided by
        its mean at initialisation, so all start near 1 before the paper's weights."""
        acc = {}
        feats = []
        with torch.no_grad():
            for _ in range(n):
                terms, fake, real = self.train_step()
                for k, v in terms.items():
                    acc.setdefault(k, []).append(float(v))
                if real is not None:
                    feats.append(critic_features(real).flatten(0, 1))
        self.loss_scale = {k: 1.0 / max(np.mean(v), 1e-8) for k, v in acc.items()}
        self.loss_scale["gen"] = 1.0 / 0.5  # LSGAN term of an untrained critic is about 0.5
        if feats:
            f = torch.cat(feats)
            self.crit_scale = f.std(0).clamp_min(1e-3)
        if self.distributed:
            for k in list(self.loss_scale):
                t = torch.tensor(self.loss_scale[k], device=self.device)
                dist.all_reduce(t)
                self.loss_scale[k] = float(t) / self.world
            if self.crit_scale is not None:
                dist.all_reduce(self.crit_scale)
                self.crit_scale /= self.world

    def fit(self) -> None:
        cfg = self.cfg
        ck_path = self.run / "checkpoint.pt"
        metrics = self.run / "metrics.jsonl"
        if self.loss_scale is None:
            self.calibrate_scales()
            self.log("loss scales at initialisation: " + ", ".join(f"{k} {v:.4g}" for k, v in self.loss_scale.items()))
        t_start = time.time()
        elapsed0 = self.elapsed
        last_ck = time.time()
        budget = cfg.minutes * 60 if cfg.minutes else float("inf")
        total = cfg.iterations
        self.keep_its = {int(x) for x in str(cfg.keep_at).split(",") if x.strip()}
        bar = Progress(total, "train", enabled=self.rank == 0 and sys.stderr.isatty())
        bar.n = self.it
        run_avg = self.run_avg
        self.log(f"generator {param_count(self.gen) / 1e6:.2f} M parameters, LSTM {self.gen.cfg.hidden}; "
                 f"{self.n_windows} windows; device {self.device}; world {self.world}; from iteration {self.it}")
        if self.rank == 0 and metrics.exists():
            _truncate_metrics(metrics, self.it)      # rows logged after the checkpoint resumed from
        try:
            self._loop(cfg, ck_path, metrics, total, budget, t_start, elapsed0, last_ck, bar, run_avg)
        except _StopNow as e:      # a second signal: mid-iteration, nothing consistent to save
            bar.close()
            if self.rank == 0:
                self.log(f"stopped at once (a second interrupt): the checkpoint {ck_path} is the last one saved"
                         + (f" (iteration {load_checkpoint(ck_path)['it']})" if ck_path.exists() else " (none yet)"))
            raise e.original from None
        except (KeyboardInterrupt, fileio.Terminated):
            bar.close()
            if self.rank == 0:
                with _signals_ignored():          # a signal now must not cut the save short
                    save_checkpoint(ck_path, self.state())
                self.log(f"interrupted at iteration {self.it}; checkpoint {ck_path} saved (rerun the command to resume)")
            raise
        bar.close()
        if self.rank == 0:
            save_checkpoint(ck_path, self.state())
            self.log(f"stopped at iteration {self.it}, {self.elapsed / 60:.1f} min of training; checkpoint {ck_path}")

    def _loop(self, cfg, ck_path, metrics, total, budget, t_start, elapsed0, last_ck, bar, run_avg) -> None:
        with _signals_between_iterations() as stop:
            self._iterations(cfg, ck_path, metrics, total, budget, t_start, elapsed0, last_ck, bar, run_avg, stop)

    def _iterations(self, cfg, ck_path, metrics, total, budget, t_start, elapsed0, last_ck, bar, run_avg, stop) -> None:
        while self.it < total:
            self.apply_lr()
            log, _, _ = self.train_step()
            if not all(math.isfinite(v) for v in log.values()):
                msg = (f"non-finite loss at iteration {self.it} ({log}); the last good checkpoint is "
                       f"{ck_path if ck_path.exists() else 'none'}")
                raise FloatingPointError(msg)
            self.it += 1
            for k, v in log.items():
                run_avg[k] = 0.95 * run_avg.get(k, v) + 0.05 * v
            self.elapsed = elapsed0 + time.time() - t_start
            if self.rank == 0:
                bar.update(1, " ".join(f"{k} {v:.3g}" for k, v in run_avg.items() if k != "total")
                           + f" L<={self.curriculum_max()}")
                if self.it % cfg.log_every == 0:
                    with open(metrics, "a") as f:
                        f.write(json.dumps({"it": self.it, "time": round(self.elapsed, 1), "trans_max": self.curriculum_max(),
                                            **{k: round(v, 6) for k, v in run_avg.items()}}) + "\n")
                    if not sys.stderr.isatty():
                        self.log(f"it {self.it} t {self.elapsed / 60:.1f} min " + " ".join(f"{k} {v:.4g}" for k, v in run_avg.items()))
            if self.rank == 0 and self.it in self.keep_its:
                save_checkpoint(self.run / f"checkpoint-{self.it}.pt", self.state())
            done = self.elapsed - elapsed0 >= budget
            if self.rank == 0 and (time.time() - last_ck > cfg.ckpt_minutes * 60 or self.it >= total or done):
                save_checkpoint(ck_path, self.state())
                last_ck = time.time()
                if metrics.exists():
                    try:
                        plot_curves(metrics, self.run / "curves.png")
                    except Exception as e:  # a plotting problem must not stop training
                        self.log(f"(curve plot skipped: {e})")
            if done:
                break
            if stop:   # Ctrl-C / SIGTERM arrived during this iteration: stop after it, with its state
                raise KeyboardInterrupt if stop[0] == signal.SIGINT else fileio.Terminated()


class _StopSignals:
    """SIGINT and SIGTERM go to ``handler`` inside the block (main thread only); the handlers
    before it are put back after."""

    def __init__(self, handler):
        self.handler, self.old = handler, {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.old[sig] = signal.getsignal(sig)
                signal.signal(sig, self.handler)
        return self

    def __exit__(self, *exc):
        for sig, h in self.old.items():
            signal.signal(sig, h if h is not None else signal.SIG_DFL)
        self.old = {}
        return False


class _signals_between_iterations(_StopSignals):
    """Ctrl-C and SIGTERM during an iteration stop the loop after it, so the checkpoint
    saved then is a whole iteration's (weights, optimisers and random states agree: a
    resumed run goes on exactly as an uninterrupted one). Interrupted inside an iteration,
    the random states had already moved on and the resumed run drifted (found by QA). A
    second signal stops at once. The block gets the list of signals noted."""

    def __init__(self):
        super().__init__(self._note)
        self.stop = []

    def __enter__(self):
        super().__enter__()
        return self.stop

    def _note(self, signum, frame):
        if self.stop:                         # the second one: now, and nothing is saved
            self.__exit__(None, None, None)
            raise _StopNow(KeyboardInterrupt() if signum == signal.SIGINT else fileio.Terminated())
        self.stop.append(signum)


class _StopNow(BaseException):
    """A second Ctrl-C / SIGTERM: the loop stops in the middle of an iteration; ``original``
    is re-raised after saying which checkpoint is left (a half-done iteration saved as a whole
    one broke the exact resume, found by QA)."""

    def __init__(self, original):
        super().__init__()
        self.original = original


def _signals_ignored() -> _StopSignals:
    """SIGINT and SIGTERM ignored while the final checkpoint is written."""
    return _StopSignals(signal.SIG_IGN)


def _truncate_metrics(path: Path, it: int) -> None:
    """Keep the metrics rows up to iteration ``it`` (a resumed run logs the rest again)."""
    rows = path.read_text().splitlines()
    keep = []
    for r in rows:
        try:
            if json.loads(r).get("it", 0) <= it:
                keep.append(r)
        except ValueError:
            continue                       # a line cut by a kill: dropped
    if len(keep) != len(rows):
        with fileio.atomic_open(path, "w") as f:
            f.write("".join(k + "\n" for k in keep))


# schedule fields a resumed run may change when they are given on the command line
RESUME_OVERRIDES = {"lr_decay_it", "lr_decay", "trans_max", "ckpt_minutes", "log_every", "threads", "bf16", "keep_at",
                    "balance", "inplace_p"}   # sampling and schedule: a later phase may change them


def parse_args(argv):
    d = TrainConfig()
    m = ModelConfig()
    ap = argparse.ArgumentParser(allow_abbrev=False, prog="python -m usdinbetween.train train", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="folder of LaFAN1-skeleton BVH files")
    ap.add_argument("--split", default=d.split, help="split rule: " + ", ".join(sorted(SPLITS)))
    ap.add_argument("--run-dir", "--run", dest="run", required=True, help="run directory (resumed when it holds a checkpoint)")
    ap.add_argument("--cache", default="", help="window cache directory")
    ap.add_argument("--init", default="", help="start from this checkpoint's generator weights (fresh optimiser)")
    for f in fields(TrainConfig):
        if f.name in ("data", "split", "run", "cache", "model", "betas"):
            continue
        v = getattr(d, f.name)
        if isinstance(v, bool):
            ap.add_argument(f"--{f.name.replace('_', '-')}", type=lambda s: s.lower() in ("1", "true", "yes"), default=v)
        else:
            ap.add_argument(f"--{f.name.replace('_', '-')}", type=type(v), default=v)
    ap.add_argument("--hidden", type=int, default=m.hidden)
    ap.add_argument("--no-tta", action="store_true")
    ap.add_argument("--no-noise", action="store_true")
    ap.add_argument("--no-zscore", action="store_true")
    ap.add_argument("--delta-interp", action="store_true",
                    help="the generator predicts corrections to interpolation toward the target (not in the paper)")
    ap.add_argument("--delta-base", choices=("linear", "velocity"), default=m.delta_base,
                    help="with --delta-interp: the step corrected is interpolation (linear) or interpolation that "
                         "also carries on the current velocity (velocity; not in the paper)")
    ap.add_argument("--base-decay", type=float, default=m.base_decay,
                    help="with --delta-base velocity: share of the current velocity kept, times 1 - 1/tta")
    ap.add_argument("--tta-clamp", type=int, default=m.tta_clamp,
                    help="time-to-arrival embedding constant beyond this many frames (paper: 25); a larger value "
                         "tells the generator how far the target is on long transitions (not in the paper)")
    ap.add_argument("--dropout", type=float, default=m.dropout,
                    help="share of the LSTM's input and output dropped while training (0: none, as in the paper)")
    return ap.parse_args(argv)


def _given_flags(argv) -> set[str]:
    return {x.split("=")[0][2:].replace("-", "_") for x in (argv if argv is not None else sys.argv[1:]) if x.startswith("--")}


def check_resume(cfg: "TrainConfig", a, given: set[str], where) -> None:
    """Refuse a resume whose command line changes what the checkpoint was trained with
    (anything but the budget and the schedule overrides): say which option, both values."""
    model_flags = {"hidden": ("hidden", a.hidden), "no_tta": ("use_tta", not a.no_tta),
                   "no_noise": ("use_noise", not a.no_noise), "no_zscore": ("zscore", not a.no_zscore),
                   "delta_interp": ("delta_interp", a.delta_interp), "delta_base": ("delta_base", a.delta_base),
                   "base_decay": ("base_decay", a.base_decay), "tta_clamp": ("tta_clamp", a.tta_clamp),
                   "dropout": ("dropout", a.dropout)}
    changed = []
    for name in sorted(given - RESUME_OVERRIDES - {"iterations", "minutes", "data", "cache", "run", "init"}):
        if name in model_flags:
            key, new = model_flags[name]
            old = cfg.model.get(key)
        elif hasattr(cfg, name):
            old, new = getattr(cfg, name), getattr(a, name)
        else:
            continue
        if old != new:
            changed.append(f"--{name.replace('_', '-')} {new} (the run has {old})")
    if changed:
        raise InputError(f"{where}: cannot resume this run with changed options: {'; '.join(changed)}. "
                         "Resume with the run's own options, or start a new run directory (--init CHECKPOINT_OR_ONNX "
                         "starts from its weights)")


def _check_ranges(a) -> None:
    """Numbers that must be positive, refused before anything is written."""
    for name in ("batch", "hidden", "iterations", "window", "trans_min", "trans_max", "n_past", "threads", "tta_clamp"):
        least = 0 if name in ("threads", "iterations") else 1     # 0 iterations: an export of the start point
        v = getattr(a, name, None)
        if v is not None and isinstance(v, (int, float)) and v < least:
            raise InputError(f"--{name.replace('_', '-')} must be at least {least} (got {v})")
    if not getattr(a, "lr", 1.0) >= 0:
        raise InputError(f"--lr must be 0 or more (got {a.lr})")
    if not getattr(a, "minutes", 0.0) >= 0:
        raise InputError(f"--minutes must be 0 (no limit) or more (got {a.minutes})")


def main(argv=None) -> int:
    a = parse_args(argv)
    _check_ranges(a)
    from .splits import check_split
    check_split(a.split)
    run = Path(a.run)
    ck_path = run / "checkpoint.pt"
    if ck_path.exists():
        ck = load_checkpoint(ck_path)
        cfg = TrainConfig.from_dict(ck["config"])
        # budget and iteration limits may change between sittings
        cfg.iterations, cfg.minutes, cfg.data, cfg.cache = a.iterations, a.minutes, a.data, a.cache or cfg.cache
        cfg.run = str(run)       # the directory resumed from, even if the run was moved or copied
        # a fine-tuning phase may change the schedule when resuming, if asked explicitly
        given = _given_flags(argv)
        check_resume(cfg, a, given, ck_path)
        for name in sorted(RESUME_OVERRIDES & given):
            if getattr(cfg, name) != getattr(a, name):
                print(f"resuming with {name} = {getattr(a, name)} (was {getattr(cfg, name)})", file=sys.stderr)
                setattr(cfg, name, getattr(a, name))
    else:
        ck = None
        cfg = TrainConfig(**{f.name: getattr(a, f.name) for f in fields(TrainConfig)
                             if f.name not in ("model", "betas") and hasattr(a, f.name)})
        mc = ModelConfig(hidden=a.hidden, use_tta=not a.no_tta, use_noise=not a.no_noise, zscore=not a.no_zscore,
                         delta_interp=a.delta_interp, delta_base=a.delta_base, base_decay=a.base_decay,
                         tta_clamp=a.tta_clamp, dropout=a.dropout)
        if a.delta_base != "linear" and not a.delta_interp:
            raise InputError(f"--delta-base {a.delta_base} needs --delta-interp")
        if not (0.0 <= a.base_decay < 1.0):
            raise InputError(f"--base-decay must be in [0, 1) (got {a.base_decay})")
        if not (0.0 <= a.dropout < 1.0):
            raise InputError(f"--dropout must be in [0, 1) (got {a.dropout})")
        cfg.model = mc.to_dict()
    tr = Trainer(cfg)
    tr.load_data()
    if ck is not None and ck.get("n_windows") not in (None, tr.n_windows):
        raise InputError(f"{ck_path}: the run was trained on {ck['n_windows']} windows, {cfg.data} now gives "
                         f"{tr.n_windows} (the data or its split changed); an exact resume needs the same data. "
                         "Start a new run directory with --init to continue from these weights")
    stats = None
    if ck is not None:
        stats = {k[len(""):]: v for k, v in ck["generator"].items() if k.endswith(("_mean", "_std"))}
    tr.build(stats)
    if ck is not None:
        tr.restore(ck)
        tr.log(f"resumed {ck_path} at iteration {tr.it}"
               + (f"; --init {a.init} is not used (the run's own checkpoint is; give a new --run-dir to start from it)"
                  if a.init else ""))
    elif a.init:
        tr.init_weights(a.init)
    if tr.rank == 0:
        run.mkdir(parents=True, exist_ok=True)     # only once the data and options are known to be usable
        from usdinbetween.interchange.fileio import atomic_open
        with atomic_open(run / "config.json", "w") as f:
            f.write(json.dumps({**asdict(cfg), "git": git_revision()}, indent=2))
    try:
        tr.fit()
    except FloatingPointError as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    finally:
        if tr.distributed and dist.is_initialized():
            dist.destroy_process_group()
    return 0
