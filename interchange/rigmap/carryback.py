"""A filled LaFAN1 clip carried back onto the user's rig, keyed as the user keyed it.

:meth:`RigMap.from_lafan1` carries poses; the fill of a keyed clip needs more on the way
back, and the command line, the Blender extension and the Python API all get it here:
key frames are the input's own, unchanged; joints the map does not drive (fingers, twist
bones, ...) are slerped between the surrounding keys instead of holding their reference
pose, the segments of a limb bone (Daz lThighTwist) in their twist only; a root-motion
joint above the hips travels with the character (:mod:`..rootmotion`);
IK target bones follow the joint they copy (:mod:`..iktargets`); and the result is checked
against the model's pose (:func:`check_output`).
"""
from __future__ import annotations

import warnings

import numpy as np

from .. import quat
from ..clip import Clip
from ..iktargets import find_targets, follow_targets
from ..rootmotion import follow_between_keys
from ..skeleton import ancestors
from .rigmap import RigMap, check_output


def onto_rig(filled: Clip, rm: RigMap | None, original: Clip) -> Clip:
    """``filled`` (the fill on LaFAN1, or on the original rig when ``rm`` is None) on
    ``original``'s rig, with ``original``'s key frames."""
    if rm is None:
        out = filled.copy()
    else:
        out = rm.from_lafan1(filled, like=original)
        out.meta = {**original.meta, **filled.meta}
        out.name, out.source = original.name, original.source
        par = original.skeleton.parents
        hips = rm.mapping["Hips"]
        mapped = {j for j in rm.mapping.values() if j is not None} | {hips}
        # only joints with no mapped joint below them: slerping one inside a mapped chain
        # (UE5 spine_02/04, neck_02) would move everything the model placed above it
        above = {a for m in mapped for a in ancestors(par, m)}
        extra = [j for j in range(len(original.skeleton)) if j not in mapped and j not in above]
        kidx = np.flatnonzero(original.keys)
        if extra and len(kidx) > 1:
            for a, b in zip(kidx[:-1], kidx[1:]):
                if b - a > 1:
                    t = (np.arange(a + 1, b) - a) / (b - a)
                    out.rotations[a + 1:b][:, extra] = quat.slerp(original.rotations[a, extra][None],
                                                                  original.rotations[b, extra][None], t[:, None])
        if len(kidx) > 1:
            _share_limb_twist(out, rm, original, kidx)
        if par[hips] >= 0:  # a root-motion bone above the hips travels with the character, not in jumps at the keys
            q = rm.up_rotation(original)
            up = np.array([0.0, 1.0, 0.0]) if q is None else quat.inv_rotate(q, np.array([0.0, 1.0, 0.0]))
            out.rotations, out.positions = follow_between_keys(out.rotations, out.positions, original.rotations,
                                                               original.positions, original.keys, par, hips, up,
                                                               hips_offset=original.skeleton.offsets[hips])
        if len(kidx):   # IK targets beside the body (UE ik_foot_l, ik_hand_gun, ...) stay on the joint they copy
            targets = find_targets(original.rotations[kidx], original.positions[kidx], par, hips, mapped)
            _say_targets_off(targets, original, kidx)
            out.rotations, out.positions = follow_targets(out.rotations, out.positions, original.rotations,
                                                          original.positions, original.keys, par, targets)
    k = original.keys
    out.rotations[k] = original.rotations[k]
    out.positions[k] = original.positions[k]
    out.keys = k.copy()
    if rm is not None:  # never a silently broken output (a wrong map, joints that cannot follow)
        check_output(rm, out, filled, where=original.source or "output")
    return out


def _in_line(rm: RigMap, a: int, segs: list[int], c: int, tol_deg: float = 3.0) -> bool:
    """Whether the links a > segs > c lie on one line in the reference pose (a twist about it moves none of them)."""
    src, ref = rm.source, rm.source_ref
    chain = [a] + segs + [c]
    dirs = [quat.rotate(ref[p], src.offsets[k]) for p, k in zip(chain[:-1], chain[1:])]
    whole = sum(dirs)
    if np.linalg.norm(whole) < 1e-9:
        return False
    cos = np.cos(np.radians(tol_deg))
    return all(np.linalg.norm(v) < 1e-6 * np.linalg.norm(whole) or np.dot(v, whole) > cos * np.linalg.norm(v) * np.linalg.norm(whole)
               for v in dirs)


def _share_limb_twist(out: Clip, rm: RigMap, original: Clip, kidx: np.ndarray) -> None:
    """Between two keys, the segments inside a limb bone (``rm.limb_chains()``: Daz
    lThighTwist, lForearmTwist) take the twist about the bone that the keys give them,
    slerped; the joint on the side the limb's twist was not read from (``rm.limb_twists``)
    gives it back: the joint above them where the limb took its last segment's twist, else
    the next joint. Every joint's position stays where ``from_lafan1`` put it, and every mapped
    joint's direction (the one giving the twist back changes only in its twist about the bone). Carried back, a segment kept its reference rotation: Daz's
    twist bones went to 0 between keys and the bend bones carried the whole twist, jumping
    by it at every key."""
    src, ref = rm.source, rm.source_ref
    R = out.rotations
    distal = {a for _, a, _, _ in rm.limb_twists(original)}
    for _, a, segs, c in rm.limb_chains():
        if not _in_line(rm, a, segs, c):
            continue
        links = segs[1:] + [c]
        for ka, kb in zip(kidx[:-1], kidx[1:]):
            if kb - ka < 2:
                continue
            t = (np.arange(ka + 1, kb) - ka) / (kb - ka)
            f = slice(ka + 1, kb)
            before = quat.identity((kb - ka - 1,))
            after = quat.identity((kb - ka - 1,))
            for s, nxt in zip(segs, links):
                lref = quat.inv_mul(ref[src.parents[s]], ref[s])
                axis = src.offsets[nxt]
                tw = [quat.twist(quat.inv_mul(lref, original.rotations[k, s]), axis) for k in (ka, kb)]
                new = quat.mul(np.broadcast_to(lref, (kb - ka - 1, 4)), quat.slerp(tw[0][None], tw[1][None], t))
                before = quat.mul(before, R[f, s])
                after = quat.mul(after, new)
                R[f, s] = new
            if a in distal:     # the limb's far end stays: the joint above gives the twist back
                R[f, a] = quat.normalize(quat.mul(quat.mul(R[f, a], before), quat.inv(after)))
            else:               # the limb's near end stays: the next joint gives it back
                R[f, c] = quat.normalize(quat.mul(quat.inv_mul(after, before), R[f, c]))


def _say_targets_off(targets: dict, original: Clip, kidx: np.ndarray) -> None:
    """A warning per IK target that some keys have off the joint it copies: the gaps next to
    those keys leave it to its own parent (it was silent, found by QA)."""
    names = original.skeleton.names
    for j, (b, on) in sorted(targets.items()):
        off = [int(k) for k in kidx[~on]]
        if off and on.any():
            shown = ", ".join(map(str, off[:6])) + (" ..." if len(off) > 6 else "")
            warnings.warn(f"{original.source or 'clip'}: IK bone {names[j]!r} is off {names[b]!r} at key frame"
                          f"{'s' if len(off) > 1 else ''} {shown}: it follows {names[b]!r} only in gaps whose keys "
                          "both have it on the joint", stacklevel=2)
