"""The generator (TG_complete / ERD-QV with target and offset conditioning) and the
two sliding critics of Robust Motion In-Betweening (Harvey et al. 2020), method.md §2-§5.

One call of :class:`Generator.step` is one frame: it is the exact graph exported to
ONNX, so feature construction (offsets, root velocity, z-scoring, time-to-arrival
embedding, noise schedule) lives here once and the runtime cannot drift from it.

Conventions (documented deviations and choices, see method.md §10):
- Per-frame state: local quaternions q (22x4, w first), root position r, contacts c.
- Root velocity is the backward difference r_t - r_{t-1}.
- tta for the input frame t is ``target_index - t`` (the last context frame has L+1,
  the last generated frame's input has 2), clamped to ``tta_clamp`` = T_max - 5 = 25.
- z_target is drawn once per transition by the caller (``noise`` = sigma * N(0, I)),
  scaled inside the graph by lambda(tta): 1 for tta >= 30, (tta-5)/25 in [5, 30), 0 below 5.
- ``delta_interp`` (a documented deviation, method.md §11-§12; Oreshkin et al. 2022, adapted
  to a causal step): the decoder's quaternion and root outputs are a correction to the
  interpolation from the current frame toward the target (root lerp, per-joint slerp with
  fraction 1 / tta), recomputed at every step, instead of to the current frame. The last
  decoder layer starts at zero, so an untrained or unsure network interpolates.
- ``delta_base = "velocity"`` (a further deviation, method.md §12): the step being corrected
  also carries on the current frame's velocity, damped toward the mean velocity still needed
  to reach the target (:func:`velocity_step`); needs the previous frame's rotations as an
  input (``prev_rot``, model contract 2). Measured on `cmu-train` windows before use: the base
  alone has 0.79 / 0.82 / 0.91 of interpolation's L2P at 5 / 15 / 30 frames there.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

NJ = 22
STATE_DIM = 4 + NJ * 4 + 3      # contacts, local quats, root velocity = 95
OFFSET_DIM = 3 + NJ * 4         # root offset, quaternion offset = 91
TARGET_DIM = NJ * 4             # target local quats = 88
OUT_DIM = NJ * 4 + 3 + 4        # dq, root velocity, contact logits = 95
FEATURE_LAYOUT_VERSION = 1

# The mirror image in the canonical frame (reflection z -> -z, left and right swapped): the training's mirror
# augmentation and the mirror-averaged export. A rotation's quaternion (w, x, y, z) becomes (w, -x, -y, z), a
# position (x, y, -z), and the foot contacts [LeftFoot, LeftToe, RightFoot, RightToe] swap feet.
MIRROR_QUAT_SIGN = (1.0, -1.0, -1.0, 1.0)
MIRROR_POS_SIGN = (1.0, 1.0, -1.0)
MIRROR_CONTACTS = (2, 3, 0, 1)


def mirror_joints() -> list:
    """For each LaFAN1 joint, the index of its mirror joint (Left* <-> Right*, the spine itself)."""
    from usdinbetween.interchange.skeleton import lafan1
    names = lafan1().names
    return [names.index("Right" + n[4:]) if n.startswith("Left") else
            names.index("Left" + n[5:]) if n.startswith("Right") else i for i, n in enumerate(names)]


@dataclass
class ModelConfig:
    hidden: int = 1024              # LSTM width (paper: uncertain, 1024-1536)
    enc_hidden: int = 512
    emb: int = 256
    dec_hidden: tuple = (512, 256)
    tta_max_trans: int = 30         # P_max of the curriculum
    tta_clamp: int = 25             # T_max(trans) - 5
    noise_full: float = 30.0        # lambda = 1 above this tta
    noise_zero: float = 5.0         # lambda = 0 below this tta
    use_tta: bool = True            # ablation: time-to-arrival embedding
    use_noise: bool = True          # ablation: scheduled target noise
    zscore: bool = True             # z-scored inputs and outputs (statistics from the training set)
    delta_interp: bool = False      # outputs are corrections to interpolation toward the target
    delta_base: str = "linear"      # with delta_interp: "linear" (interpolation) or "velocity" (velocity_step)
    base_decay: float = 0.75        # velocity_step's share of the current velocity kept (times 1 - 1/tta)
    dropout: float = 0.0            # training only: dropout on the LSTM's input and output (not in the paper)

    def to_dict(self):
        d = asdict(self)
        d["dec_hidden"] = list(self.dec_hidden)
        return d

    @classmethod
    def from_dict(cls, d):
        d = dict(d)
        if "dec_hidden" in d:
            d["dec_hidden"] = tuple(d["dec_hidden"])
        known = {f for f in cls.__dataclass_fields__}
        return cls(**{k: v for k, v in d.items() if k in known})


class PLU(nn.Module):
    """Piecewise linear unit (Nicolae 2018): alpha 0.1, c 1."""

    def __init__(self, alpha: float = 0.1, c: float = 1.0):
        super().__init__()
        self.alpha, self.c = alpha, c

    def forward(self, x):
        a, c = self.alpha, self.c
        return torch.maximum(a * (x + c) - c, torch.minimum(a * (x - c) + c, x))


def mlp(dims, final_act=True):
    layers = []
    for i in range(len(dims) - 1):
        layers.append(nn.Linear(dims[i], dims[i + 1]))
        if i < len(dims) - 2 or final_act:
            layers.append(PLU())
    return nn.Sequential(*layers)


def tta_embedding(tta: torch.Tensor, dim: int, clamp: float, basis: float = 10000.0) -> torch.Tensor:
    """Sinusoidal z_tta (B, dim): z[2i] = sin(tta / basis^(2i/d)), z[2i+1] = cos(same)."""
    t = torch.clamp(tta, max=clamp).unsqueeze(-1)
    i = torch.arange(0, dim, 2, dtype=t.dtype, device=t.device)
    freq = torch.pow(torch.tensor(basis, dtype=t.dtype, device=t.device), -i / dim)
    ang = t * freq
    return torch.stack([torch.sin(ang), torch.cos(ang)], dim=-1).reshape(*tta.shape, dim)


def noise_lambda(tta: torch.Tensor, full: float, zero: float) -> torch.Tensor:
    return torch.clamp((tta - zero) / (full - zero), 0.0, 1.0)


def quat_mul(a, b):
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack([aw * bw - ax * bx - ay * by - az * bz,
                        aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx,
                        aw * bz + ax * by - ay * bx + az * bw], dim=-1)


def quat_rotate(q, v):
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * torch.cross(u, v, dim=-1)
    return v + w * t + torch.cross(u, t, dim=-1)


def quat_slerp(a, b, t, lerp_above: float = 0.9995):
    """Shortest-arc slerp of unit quaternions (..., 4) with fraction ``t`` (..., 1); a
    normalised lerp where the two are nearly equal. Finite gradients everywhere."""
    d = (a * b).sum(-1, keepdim=True)
    b = torch.where(d < 0, -b, b)
    d = d.abs()
    theta = torch.acos(d.clamp(max=lerp_above))
    s = torch.sin(theta)
    wa = torch.sin((1.0 - t) * theta) / s
    wb = torch.sin(t * theta) / s
    near = d > lerp_above
    wa = torch.where(near, 1.0 - t, wa)
    wb = torch.where(near, t, wb)
    out = wa * a + wb * b
    return out / torch.linalg.norm(out, dim=-1, keepdim=True).clamp_min(1e-8)


def interp_step(rot, root, target_rot, target_root, tta):
    """The next frame of the interpolation from the current frame (rot (B,J,4), root (B,3))
    to the target ``tta`` frames ahead: fraction 1 / tta (the target itself when tta <= 1)."""
    f = 1.0 / tta.clamp_min(1.0)
    return quat_slerp(rot, target_rot, f.view(-1, 1, 1)), root + (target_root - root) * f.view(-1, 1)


def velocity_step(rot, prev_rot, root, prev_root, target_rot, target_root, tta, decay: float):
    """The interpolation step (:func:`interp_step`) plus the part of the current velocity
    ``v = x - prev`` that differs from the step's own, kept with weight
    ``decay * (1 - 1 / tta)`` (0 at the target): ``next = s + f * (v - (s - x))``.
    Quaternions component-wise (``prev_rot`` taken in the current frame's hemisphere), renormalised."""
    s_rot, s_root = interp_step(rot, root, target_rot, target_root, tta)
    T = tta.clamp_min(1.0)
    f = (decay * (1.0 - 1.0 / T))
    sign = torch.where((prev_rot * rot).sum(-1, keepdim=True) < 0, -1.0, 1.0)
    q = s_rot + f.view(-1, 1, 1) * (rot - sign * prev_rot - (s_rot - rot))
    q = q / torch.linalg.norm(q, dim=-1, keepdim=True).clamp_min(1e-8)
    r = s_root + f.view(-1, 1) * (root - prev_root - (s_root - root))
    return q, r


def torch_fk(rot, root, offsets, parents):
    """Global quaternions and positions (..., J, 4/3) from local quats and root position."""
    grot = [rot[..., 0, :]]
    gpos = [root]
    for j in range(1, len(parents)):
        p = parents[j]
        gpos.append(quat_rotate(grot[p], offsets[j].expand_as(root)) + gpos[p])
        grot.append(quat_mul(grot[p], rot[..., j, :]))
    return torch.stack(grot, dim=-2), torch.stack(gpos, dim=-2)


class Generator(nn.Module):
    def __init__(self, cfg: ModelConfig, offsets, parents, stats: dict | None = None):
        super().__init__()
        self.cfg = cfg
        self.parents = [int(p) for p in parents]
        self.register_buffer("offsets", torch.as_tensor(offsets, dtype=torch.float32).reshape(NJ, 3))
        E = cfg.emb
        self.enc_state = mlp([STATE_DIM, cfg.enc_hidden, E])
        self.enc_offset = mlp([OFFSET_DIM, cfg.enc_hidden, E])
        self.enc_target = mlp([TARGET_DIM, cfg.enc_hidden, E])
        self.lstm = nn.LSTMCell(3 * E, cfg.hidden)
        self.decoder = mlp([cfg.hidden, *cfg.dec_hidden, OUT_DIM], final_act=False)
        if cfg.delta_interp:
            self.zero_last_layer()
        # normalisation (identity until set_stats); buffers travel with checkpoints and ONNX
        for name, dim in (("state", STATE_DIM), ("offset", OFFSET_DIM), ("target", TARGET_DIM), ("out", OUT_DIM - 4)):
            self.register_buffer(f"{name}_mean", torch.zeros(dim))
            self.register_buffer(f"{name}_std", torch.ones(dim))
        if stats is not None:
            self.set_stats(stats)

    def zero_last_layer(self) -> None:
        """Zero the decoder's output layer: with ``delta_interp`` the step is then exactly
        the interpolation (and contact probabilities 0.5)."""
        with torch.no_grad():
            self.decoder[-1].weight.zero_()
            self.decoder[-1].bias.zero_()

    def set_stats(self, stats: dict) -> None:
        for k, v in stats.items():
            getattr(self, k).copy_(torch.as_tensor(v, dtype=torch.float32))

    def init_state(self, batch: int, device=None):
        z = torch.zeros(batch, self.cfg.hidden, device=device or self.offsets.device)
        return z, z.clone()

    def lstm_step(self, x, h, c):
        return self.lstm(x, (h, c))

    def features(self, rot, root, prev_root, contacts, target_rot, target_root):
        B = rot.shape[0]
        q = rot.reshape(B, NJ * 4)
        qt = target_rot.reshape(B, NJ * 4)
        state = torch.cat([contacts, q, root - prev_root], dim=-1)
        offset = torch.cat([target_root - root, qt - q], dim=-1)
        target = qt
        if self.cfg.zscore:
            state = (state - self.state_mean) / self.state_std
            offset = (offset - self.offset_mean) / self.offset_std
            target = (target - self.target_mean) / self.target_std
        return state, offset, target

    @property
    def uses_prev_rot(self) -> bool:
        return bool(self.cfg.delta_interp and self.cfg.delta_base == "velocity")

    def step(self, rot, root, prev_root, contacts, target_rot, target_root, tta, noise, h, c, prev_rot=None):
        """One frame. rot (B,22,4), root/prev_root/target_root (B,3), contacts (B,4),
        target_rot (B,22,4), tta (B,) frames to the target, noise (B,512) = sigma*N(0,I),
        h/c (B,H) -> next rot (normalised), next root, contacts (probabilities), h, c,
        and the raw (un-normalised) next quaternions for the quaternion loss. ``prev_rot``
        (B,22,4), the previous input frame's rotations, is needed by the velocity base only."""
        s, o, t = self.features(rot, root, prev_root, contacts, target_rot, target_root)
        hs, ho, ht = self.enc_state(s), self.enc_offset(o), self.enc_target(t)
        if self.cfg.use_tta:
            z = tta_embedding(tta, self.cfg.emb, float(self.cfg.tta_clamp))
            hs, ho, ht = hs + z, ho + z, ht + z
        ot = torch.cat([ho, ht], dim=-1)
        if self.cfg.use_noise:
            ot = ot + noise_lambda(tta, self.cfg.noise_full, self.cfg.noise_zero).unsqueeze(-1) * noise
        x = torch.cat([hs, ot], dim=-1)
        p = float(self.cfg.dropout)
        if p > 0.0 and self.training:
            x = nn.functional.dropout(x, p)
        h, c = self.lstm_step(x, h, c)
        out = self.decoder(nn.functional.dropout(h, p) if p > 0.0 and self.training else h)
        d = out[:, :NJ * 4 + 3]
        if self.cfg.zscore:
            d = d * self.out_std + self.out_mean
        B = rot.shape[0]
        base_rot, base_root = rot, root
        if self.uses_prev_rot:
            if prev_rot is None:
                raise ValueError("the velocity base needs prev_rot")
            base_rot, base_root = velocity_step(rot, prev_rot, root, prev_root, target_rot, target_root, tta,
                                                float(self.cfg.base_decay))
        elif self.cfg.delta_interp:
            base_rot, base_root = interp_step(rot, root, target_rot, target_root, tta)
        q_raw = base_rot.reshape(B, NJ * 4) + d[:, :NJ * 4]
        q_raw = q_raw.reshape(B, NJ, 4)
        q = q_raw / torch.linalg.norm(q_raw, dim=-1, keepdim=True).clamp_min(1e-8)
        r = base_root + d[:, NJ * 4:]
        ct = torch.sigmoid(out[:, NJ * 4 + 3:])
        return q, r, ct, h, c, q_raw

    def forward(self, rot, root, contacts, n_past: int, n_trans: int, target_index: int, noise=None):
        return self.rollout(rot, root, contacts, n_past, n_trans, target_index, noise)

    def rollout(self, rot, root, contacts, n_past: int, n_trans: int, target_index: int, noise=None):
        """Teacher-forced warm-up over the context, then ``n_trans`` autoregressive steps.

        rot (B,F,22,4), root (B,F,3), contacts (B,F,4) hold at least the context frames
        [0, n_past) (the first one may be a copy for velocity) and the target at
        ``target_index``. Returns predicted rot, raw rot, root, contacts of frames
        n_past .. n_past + n_trans - 1."""
        B = rot.shape[0]
        h, c = self.init_state(B, rot.device)
        if noise is None:
            noise = torch.zeros(B, 2 * self.cfg.emb, device=rot.device)
        trot, troot = rot[:, target_index], root[:, target_index]
        outs = []
        cur_rot, cur_root, cur_c = rot[:, 0], root[:, 0], contacts[:, 0]
        prev_root, prev_rot = root[:, 0], rot[:, 0]
        for t in range(n_past + n_trans - 1):
            if t < n_past:
                cur_rot, cur_root, cur_c = rot[:, t], root[:, t], contacts[:, t]
                prev_root, prev_rot = root[:, max(t - 1, 0)], rot[:, max(t - 1, 0)]
            tta = torch.full((B,), float(target_index - t), device=rot.device)
            q, r, ct, h, c, q_raw = self.step(cur_rot, cur_root, prev_root, cur_c, trot, troot, tta, noise, h, c,
                                              prev_rot=prev_rot)
            if t >= n_past - 1:
                outs.append((q, q_raw, r, ct))
            prev_root, prev_rot = cur_root, cur_rot
            cur_rot, cur_root, cur_c = q, r, ct
        q, q_raw, r, ct = (torch.stack(x, dim=1) for x in zip(*outs))
        return q, q_raw, r, ct


class SlidingCritic(nn.Module):
    """A feed-forward critic over sliding windows of ``k`` frames (1-D conv, kernel k,
    then two 1x1 convs); the per-window scores are averaged."""

    def __init__(self, in_dim: int, k: int, hidden=(512, 256)):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv1d(in_dim, hidden[0], k), nn.ReLU(),
            nn.Conv1d(hidden[0], hidden[1], 1), nn.ReLU(),
            nn.Conv1d(hidden[1], 1, 1))

    def forward(self, x):  # x (B, T, D); sequences shorter than the kernel are edge-padded
        k = self.net[0].kernel_size[0]
        if x.shape[1] < k:
            x = torch.cat([x, x[:, -1:].expand(-1, k - x.shape[1], -1)], dim=1)
        return self.net(x.transpose(1, 2)).mean(dim=(1, 2))


class Critics(nn.Module):
    """The short-term (2-frame) and long-term (10-frame) sliding critics."""

    def __init__(self, in_dim: int = 129, kernels=(2, 10)):
        super().__init__()
        self.critics = nn.ModuleList([SlidingCritic(in_dim, k) for k in kernels])

    def forward(self, x):
        return torch.stack([c(x) for c in self.critics], dim=0)  # (n_critics, B)


def critic_features(gpos: torch.Tensor, scale: torch.Tensor | None = None) -> torch.Tensor:
    """(B, T, 22, 3) global positions -> (B, T-1, 129): root velocity, root-relative
    positions and their velocities (method.md §10.6)."""
    root = gpos[:, :, :1]
    rel = (gpos[:, :, 1:] - root).flatten(2)
    rv = root[:, 1:, 0] - root[:, :-1, 0]
    relv = rel[:, 1:] - rel[:, :-1]
    x = torch.cat([rv, rel[:, 1:], relv], dim=-1)
    if scale is not None:
        x = x / scale
    return x


def param_count(m: nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())
