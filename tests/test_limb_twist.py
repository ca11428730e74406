"""A limb bone in two segments whose twist is animated (Daz Genesis 8: lThighBend >
lThighTwist > lShin, lShldrBend > lShldrTwist > lForearmBend > lForearmTwist > lHand).

Daz keeps a limb's twist about its own axis on the twist bone, and the joints below it
inherit it. On the way in LaFAN1's thigh, upper arm and forearm took the bend bone's
rotation alone: the twist went to the knee, elbow and wrist (the limbs' positions and the
hands' world rotations were right, the knee twisted 20 deg about the thigh) and the fill of
such a rig came out 6 cm (mean) / 35 cm (max) from the fill of the same motion on LaFAN1
(found by QA). On the way back the twist bones held their reference rotation between keys
and the bend bones carried the whole twist, jumping by it at every key.

The reference is physical: the sample walk put on the rig by hand from the rig's T-pose
(the rig and LaFAN1 stand in the same T-pose, so each joint's world rotation is the walk's
change from the T-pose times its own T-pose rotation), the twist segment carrying the limb's
rotation and the bend bone turned back about the bone by an animated twist.
"""
from pathlib import Path

import numpy as np
import pytest

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import read_bvh
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.kinematics import fk, local_from_global_rotations
from usdinbetween.interchange.rigmap import RigMap, onto_rig
from usdinbetween.interchange.skeleton import lafan1

import rigs

SEGMENTED = {"ThighTwist": ("ThighBend", "UpLeg"), "ShldrTwist": ("ShldrBend", "Arm"), "ForearmTwist": ("ForearmBend", "ForeArm")}


def _walk_on_genesis(twist, helper=False):
    """The walk on the Genesis rig: every joint turned from the rig's T-pose as its LaFAN1
    joint (unmapped joints as their nearest mapped ancestor); ``twist(T)`` (radians) about
    each limb's bone on its twist bone. Daz style (``helper=False``): the twist segment has
    the limb's rotation and the bend bone is turned back by the twist. Helper style: the
    bend bone has the limb's rotation and the twist bone alone is turned (its children
    undo it). Returns (skeleton, map LaFAN1 -> rig joint, rig clip, walk)."""
    sk, exp = rigs.genesis_rig(np.random.default_rng(5))
    walk = read_bvh(Path(__file__).resolve().parent.parent / "samples" / "walk_lafan1.bvh").slice(0, 90)
    lf = lafan1()
    T = walk.num_frames
    g_walk, p_walk = fk(walk.rotations, walk.positions, lf.parents)
    t_pose = RigMap.build(lf, "lafan1").target_ref              # LaFAN1's globals in the T-pose
    delta = quat.mul(g_walk, quat.inv(t_pose)[None])            # the walk's change from the T-pose
    g_rest, p_rest = fk(sk.rest_rotations, sk.offsets, sk.parents)   # the rig's rest: the same T-pose
    drive = {sk.index(r): lf.index(n) for n, r in exp.items()}
    G = np.empty((T, len(sk), 4))
    for j in range(len(sk)):
        k = j
        while k not in drive:
            k = sk.parents[k]
        G[:, j] = quat.mul(delta[:, drive[k]], g_rest[j])
    tw = {}
    for side, l in (("Left", "l"), ("Right", "r")):
        for seg, (bend, limb) in SEGMENTED.items():
            b, s = sk.index(l + bend), sk.index(l + seg)
            axis = quat.rotate(delta[:, lf.index(side + limb)], p_rest[sk.children(s)[0]] - p_rest[b])
            tw[s] = quat.from_angle_axis(twist(T), axis)        # about the bone, in the world
            if helper:
                G[:, s] = quat.mul(tw[s], G[:, s])
            else:
                G[:, b] = quat.mul(quat.inv(tw[s]), G[:, b])
    pos = np.repeat(sk.offsets[None], T, axis=0)
    pos[:, 0] = p_walk[:, 0] - p_rest[0] + sk.offsets[0]
    clip = Clip(sk, quat.unroll(local_from_global_rotations(G, sk.parents)), pos, fps=walk.fps)
    _, p = fk(clip.rotations, clip.positions, sk.parents)
    for n, r in exp.items():      # the construction: each mapped joint where the walk puts it
        assert np.abs(p[:, sk.index(r)] - p_walk[:, lf.index(n)]).max() < 1e-3, n
    return sk, exp, clip, walk


def _angles(a, b):
    return np.degrees(quat.angle(a, b))


@pytest.mark.parametrize("helper", [False, True], ids=["daz", "helper"])
def test_limb_twist_is_carried_onto_lafan1(helper):
    """LaFAN1's limbs take the twist their next joint follows: the LaFAN1 clip is the one
    of the same walk with no twist on the twist bones, and the limbs' world rotations and
    the knee, elbow and wrist's own rotations are the walk's."""
    sk, exp, clip, walk = _walk_on_genesis(lambda T: np.radians(25.0) * np.sin(np.linspace(0, 3 * np.pi, T)), helper)
    _, _, plain, _ = _walk_on_genesis(lambda T: np.zeros(T))
    out = RigMap.build(sk).to_lafan1(clip)
    ref = RigMap.build(sk).to_lafan1(plain)
    lf = lafan1()
    g_w, p_w = fk(walk.rotations, walk.positions, lf.parents)
    g_o, p_o = fk(out.rotations, out.positions, lf.parents)
    g_r, _ = fk(ref.rotations, ref.positions, lf.parents)
    same = _angles(g_o, g_r).max(0)
    assert same.max() < 0.1, dict(zip(lf.names, same.round(1)))        # was 25 deg on the limbs (Daz style)
    for n in [s + p for s in ("Left", "Right") for p in ("UpLeg", "Leg", "Arm", "ForeArm", "Hand")]:
        j = lf.index(n)
        assert _angles(g_o[:, j], g_w[:, j]).max() < 0.5, n
        if not n.endswith(("UpLeg", "Arm")):                           # the knee was twisted 25 deg
            assert _angles(out.rotations[:, j], walk.rotations[:, j]).max() < 0.5, n
    assert np.abs(p_o - p_w).max() < 0.5       # the hips' calibration tilt (1.9 deg) moves them 0.2 cm


@pytest.mark.parametrize("helper", [False, True], ids=["daz", "helper"])
def test_twist_bones_get_their_share_between_keys(helper):
    """Carried back with keys, each twist bone takes the twist the keys give it (here
    linear between keys, so the rig's own motion comes back on every frame), and the
    bend bone or the next joint gives it back: nothing else moves."""
    keys = np.zeros(90, bool)
    keys[::10] = True
    keys[-1] = True
    kt = np.flatnonzero(keys)
    rng = np.random.default_rng(2)
    kv = rng.uniform(-0.5, 0.5, len(kt))                              # twist at the keys, radians
    sk, exp, clip, walk = _walk_on_genesis(lambda T: np.interp(np.arange(T), kt, kv), helper)
    clip.keys = keys
    rm = RigMap.build(sk, calibration_pose=clip.rotations[0])
    filled = rm.to_lafan1(clip)                                       # the perfect fill: the motion itself
    out = onto_rig(filled, rm, clip)
    limbs = [sk.index(l + n) for l in "lr" for n in ("ThighBend", "ThighTwist", "Shin", "Foot", "ShldrBend", "ShldrTwist",
                                                    "ForearmBend", "ForearmTwist", "Hand")]
    err = _angles(out.rotations[:, limbs], clip.rotations[:, limbs])[~keys].max(0)
    worst = {sk.names[limbs[j]]: round(float(err[j]), 2) for j in np.argsort(err)[::-1][:6]}
    assert err.max() < 0.5, worst              # the twist bones were 0 between keys: up to 29 deg off
    mapped = [sk.index(r) for r in exp.values()]
    g_o, _ = fk(out.rotations, out.positions, sk.parents)
    g_c, _ = fk(clip.rotations, clip.positions, sk.parents)
    assert _angles(g_o[:, mapped], g_c[:, mapped]).max() < 0.5
    # every joint where it is when the twist bones do not twist (the spine's extra joints and
    # the hips' calibration tilt place the head up to 0.8 cm off the hand-built pose either way)
    _, _, plain, _ = _walk_on_genesis(lambda T: np.zeros(T))
    plain.keys = keys
    rm0 = RigMap.build(sk, calibration_pose=plain.rotations[0])
    out0 = onto_rig(rm0.to_lafan1(plain), rm0, plain)
    _, p_o = fk(out.rotations, out.positions, sk.parents)
    _, p_0 = fk(out0.rotations, out0.positions, sk.parents)
    assert np.abs(p_o - p_0).max() < 0.05


@pytest.mark.parametrize("helper", [False, True], ids=["daz", "helper"])
def test_a_twist_that_does_not_change_decides_nothing(helper):
    """A held twist (or a one-frame clip) cannot tell Daz's style from a helper's: it was
    decided by float noise, differently left and right on a symmetric rig (found by review).
    No chain is read from its last segment; left and right are alike."""
    sk, exp, clip, walk = _walk_on_genesis(lambda T: np.full(T, np.radians(10.0)), helper)
    rm = RigMap.build(sk)
    assert rm.limb_twists(clip) == []
    assert rm.limb_twists(clip.slice(0, 1)) == []
