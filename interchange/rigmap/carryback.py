"""A filled LaFAN1 clip carried back onto the user's rig, keyed as the user keyed it.

:meth:`RigMap.from_lafan1` carries poses; the fill of a keyed clip needs more on the way
back, and the command line, the Blender extension and the Python API all get it here:
key frames are the input's own, unchanged; joints the map does not drive (fingers, twist
bones, ...) are slerped between the surrounding keys instead of holding their reference
pose; a root-motion joint above the hips travels with the character (:mod:`..rootmotion`);
IK target bones follow the joint they copy (:mod:`..iktargets`); and the result is checked
against the model's pose (:func:`check_output`).
"""
from __future__ import annotations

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
        if par[hips] >= 0:  # a root-motion bone above the hips travels with the character, not in jumps at the keys
            q = rm.up_rotation(original)
            up = np.array([0.0, 1.0, 0.0]) if q is None else quat.inv_rotate(q, np.array([0.0, 1.0, 0.0]))
            out.rotations, out.positions = follow_between_keys(out.rotations, out.positions, original.rotations,
                                                               original.positions, original.keys, par, hips, up,
                                                               hips_offset=original.skeleton.offsets[hips])
        if len(kidx):   # IK targets beside the body (UE ik_foot_l, ik_hand_gun, ...) stay on the joint they copy
            targets = find_targets(original.rotations[kidx], original.positions[kidx], par, hips, mapped)
            out.rotations, out.positions = follow_targets(out.rotations, out.positions, original.rotations,
                                                          original.positions, original.keys, par, targets)
    k = original.keys
    out.rotations[k] = original.rotations[k]
    out.positions[k] = original.positions[k]
    out.keys = k.copy()
    if rm is not None:  # never a silently broken output (a wrong map, joints that cannot follow)
        check_output(rm, out, filled, where=original.source or "output")
    return out
