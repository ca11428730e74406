"""Joints inside a limb bone (Rigify's B-bone segments ``DEF-thigh.L.001``, Daz Genesis'
``lThighTwist`` / ``lShldrTwist``, a metatarsal) are rigid with the bone: carried back from
LaFAN1, each limb of the rig points where LaFAN1's limb points. They used to take a share
of the next joint's rotation, which bent the thigh in its middle and moved the knee: every
fill on these rigs was refused (foot 14-20 cm from the model's pose), found by QA."""
import numpy as np
import pytest

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import read_bvh
from usdinbetween.interchange.kinematics import clip_fk
from usdinbetween.interchange.rigmap import RigMap

import rigs

LIMBS = [(s + a, s + b) for s in ("Left", "Right") for a, b in
         (("UpLeg", "Leg"), ("Leg", "Foot"), ("Foot", "Toe"), ("Arm", "ForeArm"), ("ForeArm", "Hand"))]


@pytest.mark.parametrize("make", [rigs.rigify_rig, rigs.genesis_rig], ids=["rigify", "genesis8"])
def test_limbs_point_where_lafan1_limbs_point(make):
    sk, expected = make(np.random.default_rng(3))
    rm = RigMap.build(sk)
    walk = read_bvh("samples/walk_lafan1.bvh")
    on_rig = rm.from_lafan1(walk)
    _, p_l = clip_fk(walk)
    _, p_r = clip_fk(on_rig)
    names = walk.skeleton.names
    worst = 0.0
    for a, b in LIMBS:
        dl = p_l[:, names.index(b)] - p_l[:, names.index(a)]
        dr = p_r[:, sk.names.index(expected[b])] - p_r[:, sk.names.index(expected[a])]
        cos = np.sum(dl * dr, -1) / (np.linalg.norm(dl, axis=-1) * np.linalg.norm(dr, axis=-1))
        worst = max(worst, float(np.degrees(np.arccos(np.clip(cos, -1, 1))).max()))
    assert worst < 1.0, worst          # degrees between the rig's limb and LaFAN1's, any frame
