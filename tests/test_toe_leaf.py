"""A toe that ends the leg with no bone to read (glTF / USD: no End Site, no toe-end joint)."""
import numpy as np

from usdinbetween.interchange import quat
from usdinbetween.interchange.kinematics import fk
from usdinbetween.interchange.rigmap import match_structure
from usdinbetween.interchange.rigmap.reference import body_frame, bone_directions, FWD

import rigs


def _leg_rig(lean_deg, turn_deg):
    """World-aligned (identity) joint axes, as VRM 0.x: hips, a head leaning forward
    lean_deg, a leg with the ankle 8 cm above a toe that lies 12 cm ahead, the foot
    turned out turn_deg about the vertical. The toe is a leaf."""
    t, l = np.radians(turn_deg), np.radians(lean_deg)
    heading = np.array([np.sin(t), 0.0, np.cos(t)])
    names = ["hips", "head", "lUp", "lLeg", "lFoot", "lToe", "rUp", "rLeg", "rFoot", "rToe"]
    parents = [-1, 0, 0, 2, 3, 4, 0, 6, 7, 8]
    pos = {"hips": [0, 100, 0], "head": [0, 100 + 60 * np.cos(l), 60 * np.sin(l)]}
    for s, sg in (("l", 1), ("r", -1)):
        pos[s + "Up"] = [sg * 10, 95, 0]; pos[s + "Leg"] = [sg * 10, 52, 0]; pos[s + "Foot"] = [sg * 10, 9, 0]
        h = heading * [sg, 1, 1]
        pos[s + "Toe"] = np.array([sg * 10, 1.0, 0]) + 12 * h
    P = np.array([pos[n] for n in names], float)
    off = np.array([P[j] - P[p] if p >= 0 else P[j] for j, p in enumerate(parents)])
    return names, np.array(parents), off, quat.identity((len(names),)), heading


def test_leaf_toe_lies_flat_along_the_foot():
    # hand-computed reference: the toe lies on the ground (y = 1 cm, flat) along the foot's
    # heading; the torso's lean and the ankle's height must not pitch it, the turned-out
    # foot keeps its turn
    for lean, turn in ((2.15, 0.0), (10.0, 0.0), (5.0, 15.0)):
        names, parents, off, rot, heading = _leg_rig(lean, turn)
        m = {"Hips": 0, "Head": 1, "LeftUpLeg": 2, "LeftLeg": 3, "LeftFoot": 4, "LeftToe": 5,
             "RightUpLeg": 6, "RightLeg": 7, "RightFoot": 8, "RightToe": 9}
        g, p = fk(rot, off, parents)
        w = body_frame(p, 0, 1, 2, 6)
        d = bone_directions(off, parents, rot, m, {}, forward=quat.inv_rotate(w, np.array(FWD)), names=names)
        for j, h in ((5, heading), (9, heading * [-1, 1, 1])):
            v = quat.rotate(g[j], d[j])
            ang = np.degrees(np.arccos(np.clip(v @ h, -1, 1)))
            assert ang < 0.01, (lean, turn, names[j], v, h, ang)


def test_genesis_leaf_toe_is_the_toe_not_the_metatarsals():
    # Daz Genesis written as glTF / USD without the toes below lToe: lFoot > lMetatarsals >
    # lToe, lToe a leaf with no End Site. LaFAN1's Toe is the ball of the foot, Daz's lToe
    for frames in ("random", "identity"):
        for tmeta in (0.3, 0.5, 0.6):
            sk, exp = rigs.genesis_rig(np.random.default_rng(21))
            keep = [i for i, n in enumerate(sk.names) if "BigToe" not in n and "SmallToe" not in n]
            P = fk(sk.rest_rotations, sk.offsets, sk.parents)[1]
            idx = {n: i for i, n in enumerate(sk.names)}
            rows = []
            for i in keep:
                n = sk.names[i]
                pos = P[i]
                if n.endswith("Metatarsals"):
                    f, t = P[idx[n[0] + "Foot"]], P[idx[n[0] + "Toe"]]
                    pos = f + (t - f) * tmeta
                rows.append((n, None if sk.parents[i] < 0 else sk.names[sk.parents[i]], pos))
            sk2 = rigs.rig_from_rows(rows, np.random.default_rng(3), frames=frames)
            st = match_structure(sk2, [(sk2.rest_rotations, "rest pose")])
            got = {k: (sk2.names[v] if v is not None else None) for k, v in st.mapping.items()}
            for side in ("LeftToe", "RightToe"):
                assert got[side] == exp[side], (frames, tmeta, side, got[side], st.detail[side].reason)
