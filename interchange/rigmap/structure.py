"""Rig matching by structure: find the LaFAN1 joints of a humanoid rig from its hierarchy
and a standing pose, with joint names only as hints.

Method (small pure functions on joint positions):

1. **Hips**: a joint with two or more long branches (reach = longest bone path below a
   joint), one of which leads to the **chest**, the first joint on its longest path where
   two branches of similar reach (the arms) leave. The other long branch(es) are the legs;
   a single one is followed down to where it splits in two (a pelvis helper).
2. **Spine**: the joints between the hips and the chest, any number; the chest is Spine2,
   the first of them Spine and the one nearest the middle Spine1 (one joint: Spine1 absent;
   none: Spine and Spine1 absent). **Head**: the chain from the chest that goes up, to its
   first fork or leaf (an end marker such as ``HeadTop_End`` dropped); the first joint of it
   is the Neck. The chain stops where it turns sharply (a face root or jaw).
3. **Legs**: the ankle is a joint low on the leg (preferably where the chain turns forward,
   the foot) with the best thigh and knee above it: the thigh and knee are the pair of joints above it with straight segments
   (collinear twist joints inside them are skipped) whose length ratio is nearest LaFAN1's
   thigh/shin ratio; the toe is the joint about 3/4 along the foot. **Arms**: the hand is the
   first joint where fingers fork off (twist / roll children lying on the bone do not
   count), or the chain's end; the upper arm and elbow are chosen like the thigh and knee
   (LaFAN1's upper arm / forearm ratio); the joint before the upper arm is the clavicle.
4. **Sides** from the lateral position in the body frame: up from the hips to the chest,
   forward from the feet (ankle to toe), left = up x forward. Without a foot direction the
   sides come from the names, else from the usual +Z facing (low confidence).

Where names and structure disagree, structure wins; names only break near-ties (twist
names) and give sides when the feet say nothing. Every LaFAN1 joint gets a confidence and
a reason; every source joint left unmapped gets the reason it is skipped.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .. import quat
from ..errors import RigMapError
from ..kinematics import fk
from . import names as nm

SIDES = ("Left", "Right")
_TWISTY = re.compile(r"twist|roll|share|helper|adj|corr|bend2|\.0\d\d$|_\d\d$", re.I)
_FACE_WORDS = {"facial", "face", "jaw", "eye", "eyes", "teeth", "tongue", "brow", "brows", "lip", "lips", "cheek",
               "cheeks", "nose"}


def _is_face(name: str) -> bool:
    """A face rig's joint by a whole word of its name, namespace left out (CC_Base_FacialBone,
    jaw, eye_l; not 'Philip:Neck', 'Brown_Neck')."""
    base = re.split(r"[:|]", name)[-1]
    words = re.findall(r"[A-Z]?[a-z]+|[A-Z]+(?![a-z])", base)
    return any(w.lower() in _FACE_WORDS for w in words)


@dataclass
class JointMatch:
    joint: int | None
    confidence: float
    reason: str


@dataclass
class StructureMatch:
    mapping: dict[str, int | None]
    detail: dict[str, JointMatch]
    skipped: dict[int, str] = field(default_factory=dict)
    pose: str = "rest pose"
    notes: list[str] = field(default_factory=list)


class StructureError(RigMapError):
    """No humanoid (or more than one) found; ``doubt`` names the joints in question."""

    def __init__(self, msg: str, doubt: dict | None = None):
        super().__init__(msg)
        self.doubt = doubt or {}


@lru_cache(maxsize=1)
def lafan1_ratios() -> dict[str, float]:
    """Proportions of the LaFAN1 skeleton (facts from its offsets, one place)."""
    from ..skeleton import lafan1
    sk = lafan1()
    L = {n: float(np.linalg.norm(sk.offsets[i])) for i, n in enumerate(sk.names)}
    return {"leg": L["LeftLeg"] / L["LeftFoot"],          # thigh / shin
            "arm": L["LeftForeArm"] / L["LeftHand"],      # upper arm / forearm
            "toe": 0.75}                                  # ball of the foot, fraction of ankle -> toe tip


# ----------------------------------------------------------------- geometry helpers

class _Rig:
    def __init__(self, skeleton, pose):
        self.sk = skeleton
        self.names = skeleton.names
        self.parents = np.asarray(skeleton.parents)
        J = len(self.parents)
        self.children = [[] for _ in range(J)]
        for j in range(1, J):
            self.children[self.parents[j]].append(j)
        self.G, self.P = fk(quat.normalize(np.asarray(pose, float)), skeleton.offsets, self.parents)
        self.L = np.linalg.norm(skeleton.offsets, axis=-1)
        self.L[0] = 0.0
        # End sites in world space (the farthest one per joint)
        self.end = {}
        for j, ends in (skeleton.end_sites or {}).items():
            ends = [np.asarray(e, float) for e in ends if np.linalg.norm(e) > 1e-9]
            if ends:
                e = max(ends, key=np.linalg.norm)
                self.end[j] = (self.P[j] + quat.rotate(self.G[j], e), float(np.linalg.norm(e)))
        self.reach = np.zeros(J)
        for j in range(J - 1, -1, -1):
            r = self.end[j][1] if j in self.end else 0.0
            for c in self.children[j]:
                r = max(r, self.L[c] + self.reach[c])
            self.reach[j] = r
        self.depth = np.zeros(J, int)
        for j in range(1, J):
            self.depth[j] = self.depth[self.parents[j]] + 1

    def branch(self, c) -> float:
        return float(self.L[c] + self.reach[c])

    def longest_path(self, start) -> list[int]:
        path = [start]
        while self.children[path[-1]]:
            kids = self.children[path[-1]]
            own = self.end[path[-1]][1] if path[-1] in self.end else 0.0
            best = max(kids, key=self.branch)
            if self.branch(best) < own:
                break
            path.append(best)
        return path

    def end_point(self, path) -> np.ndarray:
        j = path[-1]
        return self.end[j][0] if j in self.end else self.P[j]

    def ancestors(self, j) -> list[int]:
        out = []
        while j >= 0:
            out.append(int(j))
            j = self.parents[j]
        return out

    def between(self, top, bottom) -> list[int]:
        """Joints strictly between ancestor ``top`` and ``bottom``, top first."""
        chain = []
        j = self.parents[bottom]
        while j >= 0 and j != top:
            chain.append(int(j))
            j = self.parents[j]
        return chain[::-1] if j == top else []

    def on_segment(self, j, m, c) -> bool:
        """Does child ``c`` of ``j`` lie on the bone from ``j`` to its main child ``m``?"""
        seg = self.P[m] - self.P[j]
        n2 = float(seg @ seg)
        if n2 < 1e-12:
            return float(np.linalg.norm(self.P[c] - self.P[j])) < 1e-6
        rel = self.P[c] - self.P[j]
        t = float(rel @ seg) / n2
        perp = np.linalg.norm(rel - t * seg)
        return -0.05 <= t <= 1.05 and perp <= 0.06 * np.sqrt(n2)


def _straight(pts: np.ndarray) -> bool:
    """Are the interior points of ``pts`` on the chord from the first to the last?"""
    if len(pts) <= 2:
        return True
    chord = pts[-1] - pts[0]
    n = np.linalg.norm(chord)
    if n < 1e-9:
        return False
    u = chord / n
    for p in pts[1:-1]:
        rel = p - pts[0]
        t = rel @ u
        if np.linalg.norm(rel - t * u) > 0.03 * n or not (-0.02 * n <= t <= 1.02 * n):
            return False
    return True


def _angle_deg(a, b) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-12 or nb < 1e-12:
        return 0.0
    return float(np.degrees(np.arccos(np.clip(a @ b / (na * nb), -1, 1))))


def _pair(rig: _Rig, path, end_idx, ratio, names) -> tuple[int, int, float, float] | None:
    """The pair (upper, middle) of path indices before ``end_idx`` whose straight segments
    have the length ratio nearest ``ratio``: (i_upper, i_middle, cost, runner-up cost)."""
    P = rig.P
    cands = []
    for t in range(0, end_idx - 1):
        for k in range(t + 1, end_idx):
            if not (_straight(P[path[t:k + 1]]) and _straight(P[path[k:end_idx + 1]])):
                continue
            a = np.linalg.norm(P[path[k]] - P[path[t]])
            b = np.linalg.norm(P[path[end_idx]] - P[path[k]])
            if a < 1e-9 or b < 1e-9:
                continue
            cost = abs(np.log(a / b) - np.log(ratio))
            cost += 0.3 * sum(bool(_TWISTY.search(names[path[i]])) for i in (t, k))
            cands.append((cost, -t, -k))  # ties: the deeper joints (zero-length helpers above)
    if not cands:
        return None
    cands.sort()
    cost, t, k = cands[0]
    second = next((c for c, tt, kk in cands[1:] if (tt, kk) != (t, k)), cost + 1.0)
    return -t, -k, float(cost), float(second)


def _conf(cost, second) -> float:
    return float(np.clip(0.55 + 0.9 * (second - cost) - 0.3 * cost, 0.3, 1.0))


# ----------------------------------------------------------------- limb parsing

def _parse_leg(rig: _Rig, start, hips, up):
    path = rig.longest_path(start)
    pts = [rig.P[j] for j in path]
    endp = rig.end_point(path)
    desc = [float((rig.P[hips] - p) @ up) for p in pts] + [float((rig.P[hips] - endp) @ up)]
    D = max(desc)
    if D <= 0:
        return None, f"the chain from {rig.names[start]!r} does not go down"
    # the ankle: low on the leg (captured poses bend the knee and point the foot, so every
    # low joint is tried; a foot that turns forward is preferred) with a thigh and knee above
    best = None
    for i in range(2, len(path)):
        if desc[i] < 0.6 * D:
            continue
        nxt = next((q for q in list(pts[i + 1:]) + [endp] if np.linalg.norm(q - pts[i]) > 1e-6), None)
        turn = nxt is None or _angle_deg(nxt - pts[i], -up) > 50.0
        pr = _pair(rig, path, i, lafan1_ratios()["leg"], rig.names)
        if pr is None:
            continue
        cost = pr[2] + (0.0 if turn else 0.3)
        if best is None or cost < best[0]:
            best = (cost, i, pr, best[0] if best else pr[3])
        elif cost < best[3]:
            best = (best[0], best[1], best[2], cost)
    if best is None:
        return None, (f"the leg chain from {rig.names[start]!r} has no thigh, knee and ankle "
                      f"({' > '.join(rig.names[j] for j in path)}); feet parented elsewhere (an IK-style rig)?")
    _, ankle, (t, k, cost, second), other = best
    second = min(second, other)
    c = _conf(cost, second)
    out = {"UpLeg": JointMatch(path[t], c, f"top of the straight thigh above the knee (thigh/shin {np.linalg.norm(pts[k] - pts[t]) / np.linalg.norm(pts[ankle] - pts[k]):.2f})"),
           "Leg": JointMatch(path[k], c, "knee: splits thigh and shin at LaFAN1's ratio"),
           "Foot": JointMatch(path[ankle], 0.95, "ankle: low on the leg, where the chain turns forward")}
    toe_c = path[ankle + 1:]
    if toe_c:
        span = np.linalg.norm(endp - pts[ankle])
        leaf = path[-1]
        if leaf not in rig.end and not rig.children[leaf] and not nm.END_MARKER.search(rig.names[leaf]):
            # a leaf that is no end marker and has no End Site (glTF, USD) is a joint with a bone of
            # its own: the toe tip lies beyond it. Its length is unknown: the bone into it, at most
            # LaFAN1's toe (1/3 of ankle -> ball). Without it Daz's lToe, the last of lFoot >
            # lMetatarsals > lToe, stood at 1.00 of the way, lMetatarsals at 0.50, and the tie went
            # to lMetatarsals on a glTF rig (the toes 54 cm off in the fill; found by QA)
            into = np.linalg.norm(pts[-1] - pts[-2])
            span += min(into, (1.0 / lafan1_ratios()["toe"] - 1.0) * span)
        fr = [np.linalg.norm(rig.P[j] - pts[ankle]) / max(span, 1e-9) for j in toe_c]
        i = int(np.argmin([abs(f - lafan1_ratios()["toe"]) for f in fr]))
        out["Toe"] = JointMatch(toe_c[i], 0.9, f"ball of the foot ({fr[i]:.2f} of the way to the toe tip)")
    else:
        out["Toe"] = JointMatch(None, 0.9, "no joint below the ankle")
    fwd = (rig.P[out["Toe"].joint] if out["Toe"].joint is not None else endp) - pts[ankle]
    if np.linalg.norm(fwd) < 1e-6:
        fwd = endp - pts[ankle]
    return {"match": out, "path": path, "forward": fwd, "length": float(np.linalg.norm(pts[k] - pts[t]) + np.linalg.norm(pts[ankle] - pts[k]))}, ""


def _is_fingers(rig: _Rig, j, main) -> bool:
    big = rig.branch(main)
    for c in rig.children[j]:
        if c != main and rig.branch(c) >= 0.3 * big and not rig.on_segment(j, main, c):
            return True
    return False


def _parse_arm(rig: _Rig, start):
    path = rig.longest_path(start)
    P = rig.P
    hand = None
    for i in range(2, len(path) - 1):
        if _is_fingers(rig, path[i], path[i + 1]):
            hand = i
            break
    reason = "wrist: fingers fork here"
    if hand is None:
        hand = len(path) - 1
        reason = "end of the arm chain"
        j = path[hand]
        if hand >= 3 and j not in rig.end and not rig.children[j]:
            last = np.linalg.norm(P[path[hand]] - P[path[hand - 1]])
            prev = np.linalg.norm(P[path[hand - 1]] - P[path[hand - 2]])
            if last < 0.5 * prev or nm.END_MARKER.search(rig.names[j]):
                hand -= 1
                reason = "end of the arm chain (before an end marker)"
    if hand < 2:
        return None, f"the arm chain from {rig.names[start]!r} is too short ({len(path)} joints)"
    pr = _pair(rig, path, hand, lafan1_ratios()["arm"], rig.names)
    if pr is None:
        return None, f"no straight upper arm and forearm before {rig.names[path[hand]]!r}"
    u, e, cost, second = pr
    c = _conf(cost, second)
    out = {"Arm": JointMatch(path[u], c, f"shoulder joint: upper arm/forearm {np.linalg.norm(P[path[e]] - P[path[u]]) / np.linalg.norm(P[path[hand]] - P[path[e]]):.2f} (LaFAN1 {lafan1_ratios()['arm']:.2f})"),
           "ForeArm": JointMatch(path[e], c, "elbow: splits upper arm and forearm at LaFAN1's ratio"),
           "Hand": JointMatch(path[hand], 0.95, reason),
           "Shoulder": (JointMatch(path[0], 0.9, "clavicle: first joint of the arm chain") if u > 0
                        else JointMatch(None, 0.8, "the upper arm leaves the chest directly"))}
    return {"match": out, "path": path}, ""


def _parse_head(rig: _Rig, start, leg, up):
    K = [start]
    while len(rig.children[K[-1]]) == 1:
        c = rig.children[K[-1]][0]
        prev = rig.P[K[-1]] - rig.P[rig.parents[K[-1]]]
        if _angle_deg(rig.P[c] - rig.P[K[-1]], prev if np.linalg.norm(prev) > 1e-6 else up) > 60.0:
            break  # a face root / jaw / eye turning forward: the neck chain ends here
        if _is_face(rig.names[c]):
            break  # a face rig's root named so (CC's CC_Base_FacialBone), however it is placed
        K.append(c)
    last = K[-1]
    if len(K) >= 2 and not rig.children[last]:
        seg = np.linalg.norm(rig.P[last] - rig.P[K[-2]])
        # a head-top marker: by its name (Mixamo's HeadTop_End is a JOINT with an End Site
        # of its own in BVH), or a leaf with no End Site too far above (LaFAN1's neck is 0.14 leg)
        if nm.END_MARKER.search(rig.names[last]) or (last not in rig.end and seg > 0.18 * leg):
            K = K[:-1]
    head = JointMatch(K[-1], 0.95, "top of the neck chain from the chest (its first fork or leaf)")
    neck = (JointMatch(K[0], 0.9, f"first joint above the chest ({len(K) - 1} neck joint(s))") if len(K) >= 2
            else JointMatch(None, 0.8, "the head leaves the chest directly"))
    return {"Head": head, "Neck": neck}


# ----------------------------------------------------------------- the match

def _similar(a, b, r=0.6) -> bool:
    return min(a, b) >= r * max(a, b)


def _find_chest(rig: _Rig, u):
    j = u
    while True:
        kids = sorted(rig.children[j], key=rig.branch, reverse=True)
        if len(kids) >= 2 and _similar(rig.branch(kids[0]), rig.branch(kids[1])) and rig.branch(kids[1]) > 0:
            return j, kids
        if not kids:
            return None, []
        j = kids[0]


def _try_hips(rig: _Rig, h, hints: dict):
    kids = [c for c in rig.children[h]]
    if len(kids) < 2:
        return None, "one branch"
    big = max(rig.branch(c) for c in kids)
    major = [c for c in kids if rig.branch(c) >= 0.35 * big]
    if len(major) < 2:
        return None, "one long branch"
    why = "no chest with two arms"
    best = None
    for u in major:
        C, ckids = _find_chest(rig, u)
        if C is None:
            continue
        up = rig.P[C] - rig.P[h]
        torso = float(np.linalg.norm(up))
        if torso < 1e-9:
            continue
        up = up / torso
        legs = [c for c in major if c != u]
        helpers = []
        if len(legs) == 1:
            j = legs[0]
            while True:
                ks = sorted(rig.children[j], key=rig.branch, reverse=True)
                if len(ks) >= 2 and _similar(rig.branch(ks[0]), rig.branch(ks[1])):
                    legs = ks[:2]
                    break
                if not ks:
                    legs = []
                    break
                helpers.append(j)
                j = ks[0]
        if len(legs) != 2:
            why = f"{len(legs)} legs below {rig.names[h]!r}"
            continue
        pl = [_parse_leg(rig, s, h, up) for s in legs]
        bad = [m for r, m in pl if r is None]
        if bad:
            why = bad[0]
            continue
        arms = ckids[:2]
        pa = [_parse_arm(rig, s) for s in arms]
        bad = [m for r, m in pa if r is None]
        if bad:
            why = bad[0]
            continue
        rest = [c for c in ckids[2:]]
        if not rest:
            why = f"no head above the chest {rig.names[C]!r}"
            continue
        head_child = max(rest, key=lambda c: float((rig.end_point(rig.longest_path(c)) - rig.P[C]) @ up))
        if float((rig.P[head_child] - rig.P[C]) @ up) < -1e-6 * torso and float((rig.end_point(rig.longest_path(head_child)) - rig.P[C]) @ up) <= 0:
            why = f"nothing goes up from the chest {rig.names[C]!r}"
            continue
        # validate: legs point down (opposite to the spine)
        ok = True
        for r, _ in pl:
            m = r["match"]
            d = rig.P[m["Foot"].joint] - rig.P[m["UpLeg"].joint]
            if d @ up > -0.5 * np.linalg.norm(d):
                ok = False
                why = f"the legs below {rig.names[h]!r} do not point away from the spine (not a standing humanoid)"
        if not ok:
            continue
        score = sum(r["length"] for r, _ in pl) + torso
        cand = dict(h=h, C=C, up=up, torso=torso, legs=[r for r, _ in pl], arms=[r for r, _ in pa],
                    head=_parse_head(rig, head_child, 0.5 * sum(r["length"] for r, _ in pl), up), helpers=helpers, score=score)
        if best is None or cand["score"] > best["score"]:
            best = cand
    return best, why


def _sides(rig: _Rig, cand, hints: dict):
    """The legs and arms ordered (left, right), the confidence and how the sides were told.
    The lateral axis is the line through the two hip joints; which end is left comes from
    the feet (left = up x forward), else from the names, else from facing +Z."""
    up, h, torso = cand["up"], cand["h"], cand["torso"]
    thighs = [l["match"]["UpLeg"].joint for l in cand["legs"]]
    lat = rig.P[thighs[0]] - rig.P[thighs[1]]
    lat = lat - (lat @ up) * up
    if np.linalg.norm(lat) < 0.02 * torso:
        raise StructureError(f"the two legs ({rig.names[thighs[0]]}, {rig.names[thighs[1]]}) are not side by side in the pose used",
                             {"legs": [rig.names[j] for j in thighs]})
    fwd = sum(l["forward"] for l in cand["legs"])
    fwd = fwd - (fwd @ up) * up
    s = float(np.cross(up, fwd) @ lat)
    if np.linalg.norm(fwd) > 0.05 * sum(l["length"] for l in cand["legs"]) and abs(s) > 0.2 * np.linalg.norm(fwd) * np.linalg.norm(lat):
        first_left, conf, how = s > 0, 1.0, "feet point forward"
    else:
        side_names = [nm._side(rig.names[j]) for j in thighs]
        if set(side_names) == {"Left", "Right"}:
            first_left, conf, how = side_names[0] == "Left", 0.7, "no foot direction: sides from the joint names"
        else:
            z = np.array([0.0, 0.0, 1.0])
            s = float(np.cross(up, z - (z @ up) * up) @ lat)
            if abs(s) < 1e-6 * np.linalg.norm(lat):
                raise StructureError("cannot tell the left leg from the right: no foot direction, no side names, and up is +Z",
                                     {"legs": [rig.names[j] for j in thighs]})
            first_left, conf, how = s > 0, 0.5, "no foot direction and no side names: assumed facing +Z"
    left = lat / np.linalg.norm(lat) * (1.0 if first_left else -1.0)
    order = {"legs": cand["legs"] if first_left else cand["legs"][::-1]}
    arms = cand["arms"]
    d = float((rig.P[arms[0]["match"]["Arm"].joint] - rig.P[arms[1]["match"]["Arm"].joint]) @ left)
    if abs(d) < 0.02 * torso:
        raise StructureError("the two arms (" + ", ".join(rig.names[a["match"]["Arm"].joint] for a in arms) + ") are not on two sides "
                             "of the body in the pose used", {"arms": [rig.names[a["match"]["Arm"].joint] for a in arms]})
    order["arms"] = arms if d > 0 else arms[::-1]
    return order, conf, how


def _describe_skipped(rig: _Rig, mapping: dict, hips: int) -> dict[int, str]:
    inv = {v: k for k, v in mapping.items() if v is not None}
    J = len(rig.names)
    anc_hips = set(rig.ancestors(hips))
    mapped = np.zeros(J, bool)
    mapped[list(inv)] = True
    below = np.zeros(J, bool)  # has a mapped descendant
    for j in range(J - 1, 0, -1):
        if mapped[j] or below[j]:
            below[rig.parents[j]] = True
    out = {}
    for j in range(J):
        if mapped[j]:
            continue
        if j in anc_hips:
            out[j] = "above the hips (root): keeps its rest pose"
            continue
        a = rig.parents[j]
        while a >= 0 and not mapped[a]:
            a = rig.parents[a]
        if a < 0 or hips not in rig.ancestors(j):
            out[j] = "outside the body (IK / control / prop bone): keeps its pose"
            continue
        owner = inv[a]
        if below[j]:
            d = next(c for c in range(j + 1, J) if mapped[c] and j in rig.ancestors(c))
            if owner == "Hips" and inv[d].endswith("UpLeg"):
                out[j] = f"hip helper (Hips -> {inv[d]}): part of the pelvis, follows Hips"
            else:
                out[j] = f"joint between mapped joints ({owner} -> {inv[d]}): rotation interpolated"
        elif owner.endswith("Hand"):
            out[j] = f"finger / hand leaf: follows {owner}"
        elif owner == "Head":
            out[j] = "head leaf (eyes, jaw, face, end): follows Head"
        elif owner.endswith(("Toe", "Foot")):
            out[j] = f"toe / foot leaf: follows {owner}"
        elif rig.children[a] and _TWISTY.search(rig.names[j]) or owner.endswith(("Arm", "ForeArm", "UpLeg", "Leg")):
            out[j] = f"twist / roll / helper on {owner}: follows it"
        else:
            out[j] = f"helper: follows {owner}"
    return out


def _hint_map(names, parents) -> tuple[str, dict]:
    pname, pmap = nm.choose_preset(names)
    if pname:
        return f"preset {pname}", pmap
    return "name rules", nm.auto_match(names, parents)


def match_structure(skeleton, poses=None, hints: dict | None = None) -> StructureMatch:
    """The LaFAN1 joints of ``skeleton`` from its structure. ``poses``: a list of
    ``(local rotations (J, 4), label)`` tried in order (default: the rest pose); the first
    in which a standing humanoid is found is used. ``hints``: LaFAN1 joint -> index from
    names (default: the preset or name rules), used for ties and reported beside."""
    names = skeleton.names
    if poses is None:
        poses = [(skeleton.rest_rotations, "rest pose")]
    hint_src, hint = ("given hints", hints) if hints is not None else _hint_map(names, skeleton.parents)
    failures = []
    for pose, label in poses:
        if pose is None:
            continue
        rig = _Rig(skeleton, pose)
        found, whys = [], {}
        for h in range(len(names)):
            if len(rig.children[h]) < 2:
                continue
            cand, why = _try_hips(rig, h, hint)
            if cand:
                found.append(cand)
            else:
                whys[h] = why
        if not found:
            top = sorted(whys, key=lambda h: -rig.reach[h])[:3]
            failures.append(f"{label}: " + ("; ".join(f"{names[h]}: {whys[h]}" for h in top) if top else "no joint with two branches"))
            continue
        found.sort(key=lambda c: -c["score"])
        for a in found:
            for b in found:
                if a["h"] < b["h"] and a["h"] not in rig.ancestors(b["h"]):
                    raise StructureError(f"two candidate skeletons: hips {names[a['h']]!r} and {names[b['h']]!r}; "
                                         "map one with a JSON map", {"Hips": [names[a["h"]], names[b["h"]]]})
        return _assemble(rig, found[0], label, hint, hint_src)
    raise StructureError("no humanoid structure found (hips with two legs, a spine to a chest with two arms, and a head): "
                         + " | ".join(failures))


def _assemble(rig: _Rig, c, label, hint, hint_src) -> StructureMatch:
    order, side_conf, side_how = _sides(rig, c, hint)
    d: dict[str, JointMatch] = {}
    d["Hips"] = JointMatch(c["h"], 1.0, "where the legs and the spine branch")
    spine = rig.between(c["h"], c["C"])
    d["Spine2"] = JointMatch(c["C"], 1.0, "chest: where the arms branch")
    if not spine:
        d["Spine"] = JointMatch(None, 0.8, "no joint between hips and chest")
        d["Spine1"] = JointMatch(None, 0.8, "no joint between hips and chest")
    else:
        d["Spine"] = JointMatch(spine[0], 0.95, f"first of {len(spine)} joint(s) between hips and chest")
        if len(spine) == 1:
            d["Spine1"] = JointMatch(None, 0.9, "only one joint between hips and chest: interpolated")
        else:
            pts = rig.P[[*spine, c["C"]]]
            cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
            i = 1 + int(np.argmin(np.abs(cum[1:-1] - 0.5 * cum[-1])))
            d["Spine1"] = JointMatch(spine[i], 0.9 if len(spine) == 2 else 0.8,
                                     f"middle of {len(spine)} joints between hips and chest")
    d.update(c["head"])
    for side, leg, arm in zip(SIDES, order["legs"], order["arms"]):
        for part, jm in list(leg["match"].items()) + list(arm["match"].items()):
            conf = jm.confidence * (side_conf if jm.joint is not None else 1.0)
            reason = jm.reason + (f"; {side.lower()}: {side_how}" if jm.joint is not None and part in ("UpLeg", "Arm") else "")
            d[side + part] = JointMatch(jm.joint, round(conf, 2), reason)
    lafan = list(nm.load_preset("lafan1")["joints"])
    d = {k: d[k] for k in lafan}
    notes = []
    for k, jm in d.items():
        hj = hint.get(k) if hint else None
        if hj is None or not hint:
            continue
        if hj == jm.joint:
            jm.reason += "; names agree"
            jm.confidence = round(min(1.0, jm.confidence + 0.1), 2)
        else:
            jm.reason += f"; names suggest {rig.names[hj]!r} ({hint_src}): structure wins"
            notes.append(f"{k}: names suggest {rig.names[hj]!r}, structure says "
                         f"{rig.names[jm.joint] if jm.joint is not None else 'none'}")
    mapping = {k: jm.joint for k, jm in d.items()}
    used = [v for v in mapping.values() if v is not None]
    if len(set(used)) != len(used):
        raise StructureError("two LaFAN1 joints fell on one source joint: " + ", ".join(
            f"{k}={rig.names[v]}" for k, v in mapping.items() if v is not None and used.count(v) > 1))
    return StructureMatch(mapping, d, _describe_skipped(rig, mapping, c["h"]), label, notes)
