"""Filling the gaps between keys of a LaFAN1 clip with the ONNX generator.

    ib = Inbetweener()                       # or Inbetweener("model.onnx")
    filled, report = ib.fill(clip)           # every gap between keys, in series
    print(report.text())
    alts = ib.variations(clip, k=4)          # four alternatives (sigma 0.5, seeds 0..3)

Clips at any frame rate are filled: the model runs at 30 fps, each gap on a 30 fps grid
laid between its two keys (:func:`interchange.resample.gap_plan`), and the result is
resampled onto the clip's own frames; keys are copied bit for bit.

A gap is a run of non-key frames between two keys (``clip.keys``). Gaps are filled in
order; each uses up to ``context_frames`` (10) frames before it as context, frames
generated for an earlier gap included, and the key after it as the target. Authored keys
are never changed. Frames before the first key or after the last one have no context or no
target: they hold the nearest key and are listed in the report.

At each key the report gives the junction: the jump (mean joint position in cm, mean local
rotation in degrees) from the last generated frame to the key, next to the typical
frame-to-frame motion of the transition; and the arrival residual, the difference between
the key and the model's own prediction of it (one more step). ``blend`` (on by default)
spreads that residual over the last ``blend_frames`` generated frames with a smoothstep
ramp, so the motion runs into the key at the model's own speed instead of jumping. Where the
frame after the key is authored too (a key that starts a clip, as in ``usdinbetween
transition``), the key's own velocity is known and the blend also matches it
(:func:`match_key_velocity`): the motion runs into the key at the speed it leaves it, with no
late catch-up swing or stop at the key.
``foot_ik`` (on by default) locks the feet during predicted contact (:mod:`.footik`).

:func:`onnx_generator` wraps the batched stepper in the benchmark's generator interface
(no blend, no IK, no noise) for ``python -m usdinbetween.train bench --model FILE.onnx``.

Never imports torch.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from usdinbetween.interchange import quat, resample
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.errors import InputError
from usdinbetween.interchange.skeleton import lafan1, lafan1_clip_mismatch

from . import footik
from .footik import global_positions
from .stepper import Stepper, check_quats, contacts_from_positions

DEFAULT_BLEND_FRAMES = 8
HOLD_TOL_CM = 0.05       # keys whose joints all lie within this (world, cm) of each other are one pose: a hold
HOLD_FADE_CM = 5.0       # ... and the hold fades into the model's transition as they differ by up to this
HOLD_FADE_DEG = 10.0     # ... or by up to this at a joint
FAST_M_PER_S = 10.0      # hips faster than this between two keys (a sprinter peaks near 12 m/s): said in the report


@dataclass
class GapReport:
    """One filled gap: generated frames ``start .. key - 1``, the key after it at ``key``."""

    start: int
    key: int
    frames: int
    context: int
    junction_pos_cm: float           # mean joint position jump, last generated frame -> key (final result)
    junction_rot_deg: float          # mean local rotation jump, same frames
    junction_pos_cm_unblended: float
    junction_rot_deg_unblended: float
    typical_pos_cm: float            # median frame-to-frame motion over the transition (context end .. key)
    typical_rot_deg: float
    arrival_pos_cm: float            # key vs the model's own prediction of it (the residual blended away)
    arrival_rot_deg: float
    blended: bool = False
    velocity_matched: bool = False   # the blend also matched the key's velocity (the frame after the key is authored)
    foot_ik: bool = False
    sliding_before_cm: float | None = None
    sliding_after_cm: float | None = None
    model_frames: int = 0            # frames generated at the model's rate (30 fps) for this gap

    @property
    def ratio(self) -> float | None:
        """Junction position jump relative to the typical frame-to-frame motion."""
        if self.typical_pos_cm < 1e-6:
            return None
        return self.junction_pos_cm / self.typical_pos_cm


@dataclass
class FillReport:
    gaps: list = field(default_factory=list)
    held: list = field(default_factory=list)       # (first, last) frame ranges held at the nearest key
    interpolated: list = field(default_factory=list)   # (first, last): gaps under 1.5 model frames, slerped
    holds: list = field(default_factory=list)      # (first, last): gaps between two identical keys, held
    notes: list = field(default_factory=list)      # what the user should know: gaps longer than trained, keys too far apart
    sigma: float = 0.0
    seed: int | None = None
    model: str = ""

    def to_dict(self) -> dict:
        d = {"model": self.model, "sigma": self.sigma, "seed": self.seed, "held": [list(h) for h in self.held],
             "interpolated": [list(h) for h in self.interpolated], "holds": [list(h) for h in self.holds],
             "notes": list(self.notes), "gaps": []}
        for g in self.gaps:
            e = asdict(g)
            e["ratio"] = g.ratio
            d["gaps"].append(e)
        return d

    def text(self) -> str:
        if not self.gaps:
            lines = ["no gaps to fill"]
        else:
            lines = [f"{len(self.gaps)} gap(s) filled (sigma {self.sigma:g})"]
        for g in self.gaps:
            r = g.ratio
            s = (f"  frames {g.start}-{g.key - 1} ({g.frames}, context {g.context}) -> key {g.key}: jump "
                 f"{g.junction_pos_cm:.2f} cm / {g.junction_rot_deg:.2f} deg (typical per frame "
                 f"{g.typical_pos_cm:.2f} cm / {g.typical_rot_deg:.2f} deg"
                 + (f", x{r:.1f}" if r is not None else "") + f"); arrival residual {g.arrival_pos_cm:.2f} cm / "
                 f"{g.arrival_rot_deg:.2f} deg" + (" blended" if g.blended else "")
                 + (", at the key's velocity" if g.velocity_matched else ""))
            if g.sliding_before_cm is not None:
                s += f"; foot sliding {g.sliding_before_cm:.2f} -> {g.sliding_after_cm:.2f} cm/contact frame"
            lines.append(s)
        lines += self.extra_lines()
        return "\n".join(lines)

    def extra_lines(self) -> list:
        """The frames not generated by the model and the notes, one line each."""
        lines = [f"  frames {a}-{b}: outside the keys, held at the nearest key" for a, b in self.held]
        lines += [f"  frames {a}-{b}: under 1.5 model frames between keys, interpolated" for a, b in self.interpolated]
        lines += [f"  frames {a}-{b}: between two identical keys, held" for a, b in self.holds]
        lines += [f"  note: {n}" for n in self.notes]
        return lines


# ---------------------------------------------------------------- helpers

def gaps_of(keys) -> list:
    """(first, key) of every run of non-key frames between two keys: frames first .. key-1
    are to be generated, ``key`` is the key after them."""
    k = np.flatnonzero(np.asarray(keys, dtype=bool))
    return [(int(a) + 1, int(b)) for a, b in zip(k[:-1], k[1:]) if b - a > 1]


def _quat_angle_deg(a, b):
    d = np.abs(np.sum(quat.normalize(a) * quat.normalize(b), axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(d, 0.0, 1.0)))


def _motion(rot, lpos, parents):
    """Per-transition-step (T-1,) mean joint position change (cm) and mean local rotation
    change (degrees)."""
    g = global_positions(rot, lpos, parents)
    dp = np.linalg.norm(g[1:] - g[:-1], axis=-1).mean(axis=-1)
    dr = _quat_angle_deg(rot[1:], rot[:-1]).mean(axis=-1)
    return dp, dr


def _grid_key(x) -> int:
    """A model-grid frame's position on the source's frame axis, to 1e-6 frames: a later gap whose
    context falls on an earlier gap's grid (keys on the 30 fps grid at 24, 25, 60 fps ...) takes
    the frames generated there instead of resampling them back from the source's frames."""
    return int(round(float(x) * 1e6))


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _tail(rot, root, frames: int):
    """Float64 copies of a transition ``rot`` (n, J, 4) / ``root`` (n, 3), ``n`` and the
    number of its last frames a blend over ``frames`` frames changes."""
    rot = np.array(rot, dtype=np.float64, copy=True)
    root = np.array(root, dtype=np.float64, copy=True)
    return rot, root, rot.shape[0], int(min(max(frames, 0), rot.shape[0]))


def blend_residual(rot, root, key_rot, key_root, pred_rot, pred_root, frames: int):
    """Spread the arrival residual (key minus the model's prediction of the key) over the
    last ``frames`` frames of a generated transition ``rot`` (n, J, 4) / ``root`` (n, 3):
    frame i of the ramp gets the fraction smoothstep((i + 1) / (frames + 1)) of it (the key
    itself would get all of it). Rotations: the per-joint residual ``key * inv(pred)`` is
    applied partially by SLERP from the identity."""
    rot, root, n, k = _tail(rot, root, frames)
    if k == 0:
        return rot, root
    w = smoothstep(np.arange(1, k + 1) / (k + 1.0))                    # (k,)
    kr = quat.normalize(key_rot)
    pr = quat.normalize(pred_rot)
    kr = np.where(np.sum(kr * pr, axis=-1, keepdims=True) < 0, -kr, kr)
    d = quat.mul(kr, quat.inv(pr))                                      # (J, 4)
    part = quat.slerp(quat.identity(d.shape[:-1])[None], d[None], w[:, None])   # (k, J, 4)
    rot[n - k:] = quat.normalize(quat.mul(part, rot[n - k:]))
    root[n - k:] += w[:, None] * (np.asarray(key_root) - np.asarray(pred_root))[None]
    return rot, root


def key_velocity(key_rot, next_rot, key_root, next_root, step: float = 1.0):
    """The velocity at a key from the frame after it, per model frame (``step`` source frames):
    ``(rot (J, 3), root (3,))``, each joint's local rotation ``inv(key) * next`` as a scaled
    angle-axis vector, and the root's translation, both times ``step``."""
    key_rot, next_rot = check_quats(key_rot, "key_velocity key_rot"), check_quats(next_rot, "key_velocity next_rot")
    if key_rot.shape != next_rot.shape or np.shape(key_root)[-1:] != (3,) or np.shape(next_root) != np.shape(key_root):
        raise InputError(f"key_velocity(key_rot (22, 4), next_rot (22, 4), key_root (3,), next_root (3,)): got shapes "
                         f"{key_rot.shape}, {next_rot.shape}, {np.shape(key_root)}, {np.shape(next_root)}")
    d = quat.inv_mul(key_rot, next_rot)
    return (quat.to_scaled_angle_axis(d) * float(step),
            (np.asarray(next_root, dtype=np.float64) - np.asarray(key_root, dtype=np.float64)) * float(step))


def match_key_velocity(rot, root, key_rot, key_root, vel_rot, vel_root, frames: int):
    """Make the step from the last frame of a generated transition ``rot`` (n, J, 4) /
    ``root`` (n, 3) into the key equal the key's own velocity ``vel_rot`` (J, 3) / ``vel_root``
    (3,) (:func:`key_velocity`). The velocity residual r (the key's velocity minus the last
    step's) is taken out of frame ``n - d`` (d = 1 .. ``frames`` frames before the key) with
    the weight h(d) = d (1 - (d - 1) / frames)^2: h(1) = 1 (the last step becomes the key's
    velocity), and the correction fades to 0 with zero slope ``frames + 1`` frames out, so
    the frames before it and the key itself are not moved. Rotations: per joint, the last
    frame is ``rot * exp(-h r)`` in the joint's local frame (exact to first order in r)."""
    rot, root, n, k = _tail(rot, root, frames)
    if k == 0:
        return rot, root
    d = np.arange(k, 0, -1, dtype=np.float64)                       # frames n-k .. n-1: k .. 1 before the key
    h = d * (1.0 - (d - 1.0) / k) ** 2
    kr = quat.normalize(key_rot)
    last = quat.normalize(rot[-1])
    last = np.where(np.sum(last * kr, axis=-1, keepdims=True) < 0, -last, last)
    r = np.asarray(vel_rot, dtype=np.float64) - quat.to_scaled_angle_axis(quat.inv_mul(last, kr))   # (J, 3)
    rot[n - k:] = quat.normalize(quat.mul(rot[n - k:], quat.from_scaled_angle_axis(-h[:, None, None] * r[None])))
    r_root = np.asarray(vel_root, dtype=np.float64) - (np.asarray(key_root, dtype=np.float64) - root[-1])
    root[n - k:] -= h[:, None] * r_root[None]
    return rot, root


def pose_difference(rot_a, pos_a, rot_b, pos_b, parents):
    """``(cm, deg)``: the largest world distance of a joint between two poses and the largest
    local rotation angle between them."""
    ga = global_positions(rot_a, pos_a, parents)
    gb = global_positions(rot_b, pos_b, parents)
    return float(np.linalg.norm(ga - gb, axis=-1).max()), float(_quat_angle_deg(rot_a, rot_b).max())


def hold_weight(rot_a, pos_a, rot_b, pos_b, parents) -> float:
    """How much of a gap is the keys' own interpolation instead of the model: 1 for two
    identical keys (every joint within ``HOLD_TOL_CM`` and 0.1 deg: an animator's hold),
    falling smoothly to 0 as the keys differ by up to ``HOLD_FADE_CM`` (a joint) or
    ``HOLD_FADE_DEG``. The model, asked for a transition between two nearly equal keys,
    walks off and back (a mid-stride pose keyed again 30 frames later: the hand 62 cm away)
    however small the difference; a hard threshold made 0.4 mm hold and 0.5 mm step (QA)."""
    d_cm, d_deg = pose_difference(rot_a, pos_a, rot_b, pos_b, parents)
    x = max((d_cm - HOLD_TOL_CM) / (HOLD_FADE_CM - HOLD_TOL_CM), (d_deg - 0.1) / (HOLD_FADE_DEG - 0.1))
    return float(1.0 - smoothstep(x))


def gap_notes(a: int, b: int, root_a, root_b, fps: float, model_frames: int, max_transition: int) -> list:
    """What a user should know about the gap between keys ``a`` and ``b`` (LaFAN1 cm):
    longer than the model's longest trained transition, or hips faster than a person runs."""
    notes = []
    if model_frames > max_transition:
        notes.append(f"frames {a + 1}-{b - 1}: {model_frames} frames at 30 fps, longer than the model's longest trained "
                     f"transition ({max_transition}); it tends to slow down mid-gap: a key in between helps")
    secs = (b - a) / float(fps)
    speed = float(np.linalg.norm(np.asarray(root_b, float) - np.asarray(root_a, float))) / 100.0 / secs
    if speed > FAST_M_PER_S:
        notes.append(f"keys {a} and {b}: the hips travel {speed * secs:.1f} m in {secs:.2f} s ({speed:.0f} m/s), faster "
                     f"than a person runs; the fill follows the keys")
    return notes


def check_lafan1_clip(clip, fps=None) -> None:
    """Refuse a clip that is not on the LaFAN1 skeleton or has no usable frame rate (any
    positive rate is fine: the in-betweener resamples; ``fps`` is ignored)."""
    sk = clip.skeleton
    where = clip.source or clip.name or "clip"
    why = lafan1_clip_mismatch(clip)
    if why is not None:
        what = (f"not on the LaFAN1 skeleton ({sk.num_joints} joints, root {sk.names[0]!r})"
                if not sk.same_topology(lafan1()) else why)
        raise InputError(f"{where}: {what}; map it onto LaFAN1 first (RigMap.to_lafan1, "
                         f"or `usdinbetween convert IN OUT --rig lafan1`)")
    if not (np.isfinite(clip.fps) and clip.fps > 0):
        raise InputError(f"{where}: frame rate {clip.fps} is not a positive number")


# ---------------------------------------------------------------- the in-betweener

class Inbetweener:
    """Fills gaps between keys with a :class:`Stepper`. ``model_path`` None: the installed
    default model. ``blend_frames``: length of the residual ramp before each key (and of the
    velocity match); ``ik_blend``: frames over which the foot locks fade in and out;
    ``match_velocity``: match the key's velocity where the frame after it is authored."""

    def __init__(self, model_path=None, threads: int | None = None, blend_frames: int = DEFAULT_BLEND_FRAMES,
                 ik_blend: int = 2, contact_threshold: float = footik.THRESHOLD, stepper: Stepper | None = None,
                 match_velocity: bool = True):
        self.stepper = stepper if stepper is not None else Stepper(model_path, threads=threads)
        self.blend_frames = int(blend_frames)
        self.match_velocity = bool(match_velocity)
        self.ik_blend = int(ik_blend)
        self.contact_threshold = float(contact_threshold)

    @property
    def context_frames(self) -> int:
        return self.stepper.context_frames

    def transition(self, context_rot, context_root, target_rot, target_root, n: int, sigma: float = 0.0,
                   seed=None, blend: bool = True, context_contacts=None, target_velocity=None):
        """One transition in world space: ``(rot (n, 22, 4), root (n, 3), contacts (n, 4),
        arrival)`` with ``arrival = (pred_rot, pred_root)`` the model's prediction of the
        target (before any blend). ``target_velocity``: the target's own velocity
        ``(rot (22, 3), root (3,))`` per model frame (:func:`key_velocity`), matched on arrival
        when given (with ``blend``)."""
        st = self.stepper
        h = st.start(context_rot, context_root, target_rot, target_root, n, sigma=sigma, seed=seed,
                     context_contacts=context_contacts)
        rot, root, con = st.generate(h)
        pred = st.peek(h)
        if blend:
            rot, root = blend_residual(rot, root, check_quats(target_rot, "target_rot"), target_root,
                                       pred.rot, pred.root, self.blend_frames)
            if target_velocity is not None:
                rot, root = match_key_velocity(rot, root, check_quats(target_rot, "target_rot"), target_root,
                                               target_velocity[0], target_velocity[1], self.blend_frames)
        return rot, root, con, (pred.rot, pred.root)

    def fill(self, clip, sigma: float = 0.0, seed=None, blend: bool = True, foot_ik: bool = True, progress=None):
        """Fill every gap of a LaFAN1 ``clip`` (any frame rate), in series. Returns ``(clip,
        report)``: a new clip at the input's frame rate whose key frames are exactly the
        input's and every other frame generated (or held, outside the first and last key),
        and a :class:`FillReport`. ``sigma`` / ``seed``: target noise (one draw per gap from
        a generator seeded with ``seed``). ``progress``: an object with ``update(k)`` (e.g.
        interchange.progress.Progress), advanced once per gap.

        The model runs at its own rate (30 fps). Each gap between keys at source frames
        ``a`` and ``b`` is generated on a model-rate grid laid so that both keys lie on it
        (:func:`interchange.resample.gap_plan`); the context is the valid frames before
        ``a`` sampled on that grid, and the generated motion is sampled back onto the
        source frames strictly between the keys. At 30 fps the grid is the clip's own
        frames and nothing is interpolated."""
        st = self.stepper
        check_lafan1_clip(clip)
        keys = np.asarray(clip.keys, dtype=bool)
        kidx = np.flatnonzero(keys)
        where = clip.source or clip.name or "clip"
        if len(kidx) == 0:
            raise InputError(f"{where}: no key frames; nothing to fill between")
        for t in kidx:   # keys must be valid: say which frame is not
            check_quats(clip.rotations[t], f"{where}: key frame {t} rotations")
            if not np.isfinite(clip.positions[t]).all():
                raise InputError(f"{where}: key frame {t} has non-finite translations")
        out = clip.copy()
        rot, pos = out.rotations, out.positions
        parents = clip.skeleton.parents
        T = clip.num_frames
        valid = keys.copy()
        contacts = np.zeros((T, 4))
        predicted = np.zeros(T, dtype=bool)
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        report = FillReport(sigma=float(sigma), seed=seed if not isinstance(seed, np.random.Generator) else None,
                            model=str(st.path))
        P = st.context_frames
        grid = {}   # the model-grid frames generated so far, by source-frame position (see _grid_key)
        floor_of = np.full(T, np.nan)   # the floor each generated frame was held above
        for s, b in gaps_of(keys):
            a = s - 1
            n, step = resample.gap_plan(a, b, clip.fps, st.fps)
            inner = np.arange(s, b)
            hold = hold_weight(rot[a], pos[a], rot[b], pos[b], parents)
            if 0.0 < hold < 1.0:
                report.notes.append(f"frames {s}-{b - 1}: keys {a} and {b} nearly the same pose: the fill is "
                                    f"{100 * hold:.0f} % their interpolation")
            if hold < 1.0:
                report.notes += gap_notes(a, b, pos[a, 0], pos[b, 0], clip.fps, n, st.max_transition)
            if hold >= 1.0 or n == 0:
                # an animator's hold (the keys say so), or keys closer than 1.5 model frames:
                # the keys' own interpolation, nothing for the model to generate
                r_in, p_in = resample.sample_frames(rot[[a, b]], pos[[a, b]], (inner - a) / (b - a))
                rot[s:b], pos[s:b] = r_in, p_in
                valid[s:b] = True
                (report.holds if hold >= 1.0 else report.interpolated).append((int(s), int(b - 1)))
                if progress is not None:
                    progress.update(1)
                continue
            v0 = a
            while v0 - 1 >= 0 and valid[v0 - 1]:
                v0 -= 1
            c = int(min(P, 1 + np.floor((a - v0) / step + 1e-9)))
            cx = a - step * np.arange(c - 1, -1, -1)                  # context on the model grid, last = a
            cx[-1] = a
            c_rot, c_pos = resample.sample_frames(rot, pos, cx)
            near = resample.nearest_frames(cx, T)
            cc = contacts_from_positions(global_positions(c_rot, c_pos, parents))
            cc[predicted[near]] = contacts[near][predicted[near]]
            for i, x in enumerate(cx):   # context on an earlier gap's grid: its generated frames themselves
                hit = grid.get(_grid_key(x))
                if hit is not None:
                    c_rot[i], c_pos[i], cc[i] = hit
            g_rot, g_root, g_con, (p_rot, p_root) = self.transition(
                c_rot, c_pos[:, 0], rot[b], pos[b, 0], n, sigma=sigma, seed=rng, blend=False,
                context_contacts=cc)
            key_rot = check_quats(rot[b], "key")
            if hold > 0.0:   # nearly equal keys: that much of the keys' own interpolation
                t_in = (np.arange(1, n + 1) / (n + 1.0))[:, None]
                g_rot = quat.slerp(g_rot, quat.slerp(c_rot[-1][None], key_rot[None], t_in), hold)
                g_root = (1.0 - hold) * g_root + hold * (c_pos[-1, 0][None] + t_in * (pos[b, 0] - c_pos[-1, 0])[None])
                p_rot, p_root = quat.slerp(p_rot, key_rot, hold), (1.0 - hold) * p_root + hold * pos[b, 0]
            # the gap on the model grid: context (ending with key a), n generated, key b
            w_rot = np.concatenate([c_rot, g_rot, rot[b:b + 1]], axis=0)
            w_pos = np.concatenate([c_pos, np.repeat(c_pos[-1:], n, axis=0), pos[b:b + 1]], axis=0)
            w_pos[c:c + n, 0] = g_root
            gen = slice(c, c + n)
            # junction before blending
            dp0, dr0 = _motion(w_rot[c - 1:], w_pos[c - 1:], parents)
            pred_lp = pos[b].copy()
            pred_lp[0] = p_root
            ap = float(np.linalg.norm(global_positions(key_rot, pos[b], parents)
                                      - global_positions(p_rot, pred_lp, parents), axis=-1).mean())
            ar = float(_quat_angle_deg(key_rot, p_rot).mean())
            nxt = kidx[kidx > b]
            into_hold = bool(len(nxt) and nxt[0] - b > 1 and
                             hold_weight(rot[b], pos[b], rot[nxt[0]], pos[nxt[0]], parents) >= 1.0)
            authored_next = bool(b + 1 < T and keys[b + 1])
            matched = bool(blend and self.match_velocity and (authored_next or into_hold))
            if blend:
                w_rot[gen], w_pos[gen, 0] = blend_residual(g_rot, g_root, key_rot, pos[b, 0], p_rot, p_root,
                                                           self.blend_frames)
            if matched:   # the frame after the key is authored, or a hold follows: arrive at the key's own velocity
                if authored_next:
                    v_rot, v_root = key_velocity(key_rot, check_quats(rot[b + 1], f"{where}: key frame {b + 1} rotations"),
                                                 pos[b, 0], pos[b + 1, 0], step)
                else:          # into a hold: standing still
                    v_rot, v_root = np.zeros((key_rot.shape[0], 3)), np.zeros(3)
                w_rot[gen], w_pos[gen, 0] = match_key_velocity(w_rot[gen], w_pos[gen, 0], key_rot, pos[b, 0],
                                                               v_rot, v_root, self.blend_frames)
            gr = GapReport(start=s, key=b, frames=b - s, context=c, junction_pos_cm=0.0, junction_rot_deg=0.0,
                           junction_pos_cm_unblended=float(dp0[-1]), junction_rot_deg_unblended=float(dr0[-1]),
                           typical_pos_cm=float(np.median(dp0[:-1])), typical_rot_deg=float(np.median(dr0[:-1])),
                           arrival_pos_cm=ap, arrival_rot_deg=ar, blended=bool(blend), velocity_matched=matched,
                           model_frames=n)
            # contacts over the window: the model's where it predicted them, else from foot speeds;
            # on generated frames also the feet that are low and nearly still (footik.planted)
            w_gpos = global_positions(w_rot, w_pos, parents)
            w_con = contacts_from_positions(w_gpos)
            w_con[:c][predicted[near]] = cc[predicted[near]]
            w_con[gen] = np.maximum(g_con, footik.planted(w_gpos)[gen])
            if foot_ik:
                # the lock holds the model's contacts only on feet low and slow enough to hold
                # (footik.lock_contacts: not a foot it calls planted in the air or on its way)
                predicted_full = np.zeros_like(w_con)
                predicted_full[gen] = g_con
                lock_con = w_con.copy()
                lock_con[gen] = footik.lock_contacts(predicted_full, w_gpos)[gen]
                editable = np.zeros(len(w_rot), dtype=bool)
                editable[gen] = True
                sub = Clip(clip.skeleton, w_rot, w_pos, fps=st.fps, keys=~editable, name=clip.name, source=clip.source)
                fixed, (before, after) = footik.apply_foot_ik(sub, lock_con, editable, self.contact_threshold,
                                                              self.ik_blend)
                w_rot[gen] = fixed.rotations[gen]
                gr.foot_ik, gr.sliding_before_cm, gr.sliding_after_cm = True, before, after
                # and no foot below the floor the context and the key stand on; a context frame an
                # earlier gap generated counts as that gap's floor, not its own height (a foot left 1 cm
                # under lowered the next gap's floor by as much: 1.9-2.9 cm under the keys by the
                # later gaps of the sample; found by QA)
                ctx_floor = floor_of[near]
                carried = np.isfinite(ctx_floor) & ~keys[near]
                floor = footik.floor_height(w_gpos, np.r_[np.flatnonzero(~carried), len(w_rot) - 1])
                if carried.any():
                    floor = min(floor, float(ctx_floor[carried].min()))
                w_rot = footik.keep_above_floor(w_rot, w_pos[:, 0], w_pos, parents, floor, editable)
                floor_of[s:b] = floor
            dp1, dr1 = _motion(w_rot[-2:], w_pos[-2:], parents)
            gr.junction_pos_cm, gr.junction_rot_deg = float(dp1[-1]), float(dr1[-1])
            # back onto the source frames strictly between the keys
            u = (inner - a) / step
            if step == 1.0:
                u = (inner - a).astype(np.float64)
            rot[s:b], pos[s:b] = resample.sample_frames(w_rot, w_pos, u + (c - 1))
            un = resample.nearest_frames(u, n + 2)
            contacts[s:b] = w_con[c - 1:][un]
            for i in range(n):
                grid[_grid_key(a + step * (i + 1))] = (w_rot[c + i].copy(), w_pos[c + i].copy(), w_con[c + i].copy())
            predicted[s:b] = True
            valid[s:b] = True
            report.gaps.append(gr)
            if progress is not None:
                progress.update(1)
        # outside the first / last key: hold
        first, last = int(kidx[0]), int(kidx[-1])
        if first > 0:
            rot[:first], pos[:first] = rot[first], pos[first]
            report.held.append((0, first - 1))
        if last < T - 1:
            rot[last + 1:], pos[last + 1:] = rot[last], pos[last]
            report.held.append((last + 1, T - 1))
        rot[keys], pos[keys] = clip.rotations[keys], clip.positions[keys]   # authored keys, bit for bit
        out.keys = keys.copy()
        out.meta = dict(out.meta)
        out.meta["inbetween"] = report.to_dict()
        return out, report

    def variations(self, clip, k: int, sigma: float = 0.5, seed: int = 0, blend: bool = True,
                   foot_ik: bool = True) -> list:
        """``k`` alternative fills of ``clip`` with target noise ``sigma`` and seeds
        ``seed, seed + 1, ...``; each clip's report is in ``clip.meta['inbetween']``."""
        k = int(k)
        if k < 1:
            raise InputError(f"variations: k must be at least 1 (got {k})")
        return [self.fill(clip, sigma=sigma, seed=int(seed) + i, blend=blend, foot_ik=foot_ik)[0] for i in range(k)]


# ---------------------------------------------------------------- benchmark interface

def onnx_generator(path=None, n_past: int = 10, threads: int | None = 0, stepper: Stepper | None = None):
    """A generator for ``usdinbetween.train.metrics`` from an ONNX model:
    ``gen(ctx_rot (B, P, J, 4), ctx_root (B, P, 3), target_rot (B, J, 4), target_root (B, 3), n)
    -> (rot (B, n, J, 4), root (B, n, 3))``, all B transitions stepped together by the
    batched stepper, with the last ``n_past`` context frames, no noise, no blend, no foot
    IK. ``threads`` 0: onnxruntime's default thread count (throughput over latency).

    Context contacts are computed from the context's foot speeds with the training rule;
    the last context frame copies the previous frame's label (training labelled it with
    the next, ground-truth frame, which a generator is not given)."""
    st = stepper if stepper is not None else Stepper(path, threads=threads)
    n_past = int(n_past)
    if n_past < 1:
        raise InputError(f"n_past must be at least 1 (got {n_past})")

    def generator(ctx_rot, ctx_root, target_rot, target_root, n):
        ctx_rot = np.asarray(ctx_rot, dtype=np.float64)[:, -n_past:]
        ctx_root = np.asarray(ctx_root, dtype=np.float64)[:, -n_past:]
        h = st.start_batch(ctx_rot, ctx_root, target_rot, target_root, int(n))
        rot, root, _ = st.generate(h)
        return rot, root

    generator.stepper = st
    return generator
