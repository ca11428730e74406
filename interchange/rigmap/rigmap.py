"""RigMap: carry clips from any humanoid rig onto the 22-joint LaFAN1 skeleton and back.

Method (interchange.md §3.3-§4): both skeletons are calibrated into one canonical
T-pose (``reference.py``). For a mapped joint the world-space change from the reference
pose, ``delta = G * inv(R_ref)``, is the same on both rigs, so
``G_target = G_source * inv(R_source_ref) * R_target_ref``. Joints one side lacks are
absorbed: a missing LaFAN1 joint (Bandai has no Spine1) gets a delta slerped between its
nearest mapped ancestor and descendant; an extra source joint (UE5 spine_02, CMU
LHipJoint) does the same on the way back; extra leaves (fingers, twist and IK bones)
follow their parent; an extra root above the hips (Bandai joint_Root, UE root) keeps its
rest transform. The root translation is carried at the mid-point of the two hip joints
and scaled by the ratio of leg lengths.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import quat, upaxis
from ..clip import Clip
from ..errors import InputError, RigMapError
from ..kinematics import fk, local_from_global_rotations
from ..skeleton import Skeleton, ancestors, lafan1
from . import names as nm
from . import restcarry
from .reference import CANONICAL, globals_from_axes, reference_globals
from .structure import StructureError, StructureMatch, match_structure

LAFAN1_JOINTS = lafan1().names
STRUCTURE_SURE = 0.7     # below this confidence on a joint where a preset's names disagree, the names win


def _leg_length(gpos: np.ndarray, m: dict) -> float:
    sides = []
    for s in ("Left", "Right"):
        hip, knee, ankle = (gpos[m[s + p]] for p in ("UpLeg", "Leg", "Foot"))
        sides.append(np.linalg.norm(knee - hip) + np.linalg.norm(ankle - knee))
    return float(np.mean(sides))


def _absorb_plan(parents, mapped: np.ndarray, follow=()):
    """For each unmapped joint: (ancestor, descendant, fraction) for slerping deltas, or
    (ancestor, None, 0) to follow the ancestor (leaves, and the joints in ``follow``), or
    None for joints above every mapped one."""
    parents = np.asarray(parents)
    J = len(parents)
    children = [[] for _ in range(J)]
    for j in range(1, J):
        children[parents[j]].append(j)
    plan = {}
    for j in range(J):
        if mapped[j]:
            continue
        a, steps_up = parents[j], 1
        while a >= 0 and not mapped[a]:
            a, steps_up = parents[a], steps_up + 1
        if a < 0:
            plan[j] = None
            continue
        # mapped descendants reachable through unmapped joints only
        found, frontier = [], [(c, 1) for c in children[j]]
        while frontier:
            c, d = frontier.pop()
            if mapped[c]:
                found.append((c, d))
            else:
                frontier += [(g, d + 1) for g in children[c]]
        if len(found) == 1 and j not in follow:
            d, steps_down = found[0]
            plan[j] = (int(a), int(d), steps_up / (steps_up + steps_down))
        else:
            plan[j] = (int(a), None, 0.0)
    return plan


def _transfer(deltas_known: dict[int, np.ndarray], ref: np.ndarray, parents, rest_local: np.ndarray, T: int,
              follow=()) -> np.ndarray:
    """Global rotations (T, J, 4) on one rig from the deltas of its mapped joints."""
    J = len(parents)
    mapped = np.zeros(J, bool)
    mapped[list(deltas_known)] = True
    plan = _absorb_plan(parents, mapped, follow)
    deltas = np.empty((T, J, 4))
    for j, d in deltas_known.items():
        deltas[:, j] = d
    G = np.empty((T, J, 4))
    for j in range(J):
        if mapped[j]:
            G[:, j] = quat.mul(deltas[:, j], ref[j])
            continue
        pl = plan[j]
        if pl is None:  # above the hips: keep the rest transform
            p = parents[j]
            G[:, j] = rest_local[j] if p < 0 else quat.mul(G[:, p], rest_local[j])
            deltas[:, j] = quat.mul_inv(G[:, j], ref[j])
            continue
        a, d, t = pl
        deltas[:, j] = deltas[:, a] if d is None else quat.slerp(deltas[:, a], deltas[:, d], t)
        G[:, j] = quat.mul(deltas[:, j], ref[j])
    return quat.normalize(G)


def _own_poses(src: Skeleton) -> list[tuple[np.ndarray, str]]:
    """The rig's own reference poses, best first: the pose it was skinned in where the file
    has one apart from its rest pose (Blender's USD rest pose is a frame of the animation),
    then the rest pose."""
    bind = [] if src.bind_rotations is None else [(src.bind_rotations, "bind pose")]
    return bind + [(src.rest_rotations, "rest pose")]


def _preset_poses(preset: dict, src: Skeleton) -> list[tuple[np.ndarray, str]]:
    """The standing reference poses a preset stores: explicit axes or local rotations."""
    out = []
    calib = preset.get("calibration", "rest")
    if isinstance(calib, dict) and "axes" in calib:
        out.append((local_from_global_rotations(globals_from_axes(src.names, calib["axes"]), src.parents), "preset axes"))
    if "calibration_pose" in preset:
        pose = src.rest_rotations.copy()
        for n, q in preset["calibration_pose"].items():
            if n in src.names:
                pose[src.index(n)] = q
        out.append((pose, f"preset pose ({preset.get('calibration_source', 'stored')})"))
    return out


@dataclass
class RigMap:
    """A source rig <-> LaFAN1 correspondence with calibrated reference poses."""

    source: Skeleton
    mapping: dict[str, int | None]          # LaFAN1 joint -> source joint index
    preset: str = "auto"
    source_ref: np.ndarray | None = None    # (Js, 4) source globals in the canonical T-pose
    target_ref: np.ndarray | None = None    # (22, 4) LaFAN1 globals in the canonical T-pose
    scale: float = 1.0                      # LaFAN1 leg length / source leg length
    target: Skeleton = field(default_factory=lafan1)
    notes: list[str] = field(default_factory=list)
    structure: StructureMatch | None = None   # per-joint confidence and reason, when found by structure
    placements: list = field(default_factory=list)  # (joint, LaFAN1-parent joint, offset): not a parent chain
    body_height: float = 0.0                # LaFAN1 height in the canonical T-pose (cm)
    bounds: dict = field(default_factory=dict)  # LaFAN1 joint -> proportion mismatch bound (cm, LaFAN1 scale)
    turned: tuple | None = None              # (R, s): the source is LaFAN1 with every bone turned by R, scaled by s
    rest_carry: object = None                # restcarry.RestCarry: LaFAN1 inside the rig, its rest pose LaFAN1's zero pose

    # ----------------------------------------------------------------- building
    @classmethod
    def build(cls, skeleton: Skeleton, rig: str | dict | None = None, calibration_pose: np.ndarray | None = None,
              source_name: str = "") -> "RigMap":
        """``rig``: None/"auto" (preset by joint names, else name matching), a preset
        name, a path to a JSON map, or a parsed JSON dict. ``calibration_pose``: local
        rotations (J, 4) of a standing pose, used when the rig has no usable rest pose."""
        where = source_name or skeleton.name or "rig"
        names = skeleton.names
        preset_data: dict = {}
        structure = None
        notes: list[str] = []
        if rig is None or rig == "auto":
            pname, mapping, preset_data, structure, notes = cls._auto(skeleton, calibration_pose, where)
        elif isinstance(rig, dict) or str(rig).endswith(".json"):
            if isinstance(rig, dict):
                data, src = rig, "map"
            else:
                try:
                    data = json.loads(Path(rig).read_text())
                except (OSError, json.JSONDecodeError) as e:
                    raise RigMapError(f"{rig}: cannot read the JSON rig map ({e})") from None
                src = str(rig)
            mapping = nm.map_from_json(data, names, src)
            pname, preset_data = f"json:{Path(str(rig)).name}" if not isinstance(rig, dict) else "json", data
        else:
            preset_data = nm.load_preset(str(rig))
            pname, mapping = str(rig), nm.match_preset(preset_data, names)
        missing = nm.missing_required(mapping)
        if missing:
            raise RigMapError(f"{where}: cannot map the rig onto LaFAN1 (preset {pname}): no joint for {', '.join(missing)}. "
                              f"Joints found: {', '.join(names[:30])}{' ...' if len(names) > 30 else ''}. "
                              f"Write a JSON map ({{\"joints\": {{\"Hips\": \"<your hips>\", ...}}}}) and pass it with --rig.")
        rm = cls(source=skeleton, mapping=mapping, preset=pname, notes=notes, structure=structure)
        rm._calibrate(preset_data, calibration_pose, where)
        lafan = lafan1()
        if (len(skeleton) == len(lafan) and np.array_equal(skeleton.parents, lafan.parents)
                and all(mapping.get(n) == i for i, n in enumerate(lafan.names))):
            # LaFAN1's skeleton under other names, in other units or axes: carried exactly by
            # one turn and scale, with no calibration pose to choose (a first-frame calibration
            # of a renamed LaFAN1 rig put its forearm 97 deg off)
            rm.turned = upaxis.bone_frame_rotation(skeleton.offsets, lafan.offsets, allow_identity=True)
            if rm.turned is not None:
                rm.scale = 1.0 / rm.turned[1]
                deg = np.degrees(quat.angle(rm.turned[0], quat.identity(())))
                rm.notes.append("LaFAN1's skeleton" + (f" with every bone turned {deg:.0f} deg (exported in other axes)" if deg > 1 else "")
                                + (f", scaled {rm.turned[1]:.3g}x" if abs(rm.turned[1] - 1) > 1e-3 else "") + ": carried exactly")
        if rm.turned is None:
            rm.rest_carry = restcarry.find(skeleton, mapping, lafan)
            if rm.rest_carry is not None:
                rm.scale = 1.0 / rm.rest_carry.s
                rm.notes.append("LaFAN1's skeleton with joint axes of its own (its rest pose LaFAN1's zero pose"
                                + (", under extra root joints" if len(skeleton) > len(lafan) else "") + "): carried exactly")
        return rm

    def _unturn(self, clip: Clip) -> Clip:
        """A clip on a turned LaFAN1 source (``turned``) as a LaFAN1 clip: bones turned back, cm."""
        R, s = self.turned
        c = upaxis.rebase_bones(clip, quat.inv(R))
        # the rig's own bone lengths (within 2 % of LaFAN1's), as a LaFAN1 file of it would carry
        return Clip(self.target, c.rotations, c.positions / s, fps=clip.fps, keys=clip.keys.copy(),
                    name=clip.name, source=clip.source, meta=dict(clip.meta))

    @staticmethod
    def _auto(skeleton: Skeleton, calibration_pose, where: str):
        """The map found by structure (``structure.py``), names as hints. A preset whose
        names fit gives the same map (then its calibration data is used); where they
        disagree structure wins. When no humanoid structure is found (an IK-style rig whose
        feet are not below the legs) a preset that fits by names is used, else RigMapError."""
        names = skeleton.names
        if skeleton.humanoid:       # the file says which joint is which (VRM): its word, the sides checked
            return "humanoid", dict(skeleton.humanoid), {}, None, ["joints from the file's humanoid bones (VRM)"]
        pname, pmap = nm.choose_preset(names)
        poses = _own_poses(skeleton)
        if pname:  # a known rig whose rest pose is not standing (LaFAN1, Bandai): its stored pose
            poses += _preset_poses(nm.load_preset(pname), skeleton)
        if calibration_pose is not None:
            poses.append((np.asarray(calibration_pose, float), "first frame of the clip"))
        try:
            st = match_structure(skeleton, poses, hints=pmap if pname else None)
        except StructureError as e:
            if pname and "Hips" not in e.doubt:  # not for two candidate skeletons
                return pname, pmap, nm.load_preset(pname), None, [
                    f"structure: {e}; mapped by the names of preset {pname}"]
            raise RigMapError(f"{where}: cannot map the rig onto LaFAN1: {e}. Run `usdinbetween rigmap {where} -o map.json`, "
                              "check and edit the map, and pass it with --rig-map map.json") from None
        notes = [f"joints found by structure in the {st.pose}"] + st.notes
        if pname and pmap == st.mapping:
            return pname, st.mapping, nm.load_preset(pname), st, notes
        if pname:
            diff = [k for k in st.mapping if pmap.get(k) != st.mapping[k]]
            unsure = min(st.detail[k].confidence for k in diff)
            if unsure < STRUCTURE_SURE:
                # a pose that hardly stands (a deep crouch as the rest pose) shifted every leg joint
                # one down with confidence 0.5-0.66 (found by QA): a whole preset's names win then
                return pname, pmap, nm.load_preset(pname), None, notes + [
                    f"structure unsure in the {st.pose} (confidence {unsure:.2f} on {', '.join(diff)}): "
                    f"mapped by the names of preset {pname}"]
            notes.append(f"preset {pname} disagrees on {', '.join(diff)}: structure wins")
        return "structure", st.mapping, {}, st, notes

    def _calibrate(self, preset: dict, calibration_pose, where: str) -> None:
        tgt = self.target
        lafan = nm.load_preset("lafan1")
        tg = globals_from_axes(tgt.names, lafan["calibration"]["axes"])
        tmap = {n: i for i, n in enumerate(tgt.names)}
        self.target_ref = reference_globals(tgt.offsets, tgt.parents, local_from_global_rotations(tg, tgt.parents), tmap)
        src = self.source
        # (pose, note): the first standing one is used. A preset's pose stands along +Y by
        # definition; on a rig whose bone axes are not the preset's it does not, and is left
        # out. The rig's own poses may stand along +Z (a Z-up rig): turned Y up.
        candidates = [(p, note) for p, note in _preset_poses(preset, src) if self._stands_y_up(p)]
        candidates += [(self._y_up_pose(p), note) for p, note in _own_poses(src)]
        if calibration_pose is not None:
            candidates.append((self._y_up_pose(np.asarray(calibration_pose, float)), "first frame of the clip"))
        pose = next((p for p, note in candidates if self._plausible(p) and not self.notes.append(f"calibrated on the {note}")), None)
        if pose is None:
            raise RigMapError(f"{where}: none of the rig's reference poses ({', '.join(n for _, n in candidates)}) is a standing pose "
                              "(legs pointing down); give a standing 'calibration_pose' in a JSON map, or convert a clip that starts standing")
        self.source_ref = reference_globals(src.offsets, src.parents, pose, self.mapping, src.end_sites, src.names)
        if self.structure is None:      # a map by names or given: the sides must be the body's
            self._check_sides(pose, where)
        _, sp = fk(pose, src.offsets, src.parents)
        _, tp = fk(quat.identity((len(tgt),)), tgt.offsets, tgt.parents)
        self.scale = _leg_length(tp, tmap) / _leg_length(sp, self.mapping)
        self._chains(pose, where)

    def hip_helpers(self) -> set[int]:
        """Unmapped rig joints between the hips and a thigh (CMU LHipJoint, Daz lButtock,
        CC Pelvis): part of the pelvis, so they keep their reference rotation relative to
        the hips (the hip joints stay rigid in the pelvis, as on LaFAN1) instead of taking
        a share of the thigh's rotation."""
        out, src, h = set(), self.source, self.mapping["Hips"]
        for side in ("Left", "Right"):
            j = self.mapping.get(side + "UpLeg")
            j = src.parents[j] if j is not None else -1
            while j >= 0 and j != h:
                out.add(int(j))
                j = src.parents[j]
        return out

    def limb_chains(self) -> list[tuple[str, int, list[int], int]]:
        """Limb bones the rig splits into segments: (LaFAN1 joint, its rig joint, the unmapped
        joints inside the bone root first, the rig joint of the next LaFAN1 joint). Rigify's
        ``DEF-thigh.L.001``, Daz's ``lThighTwist``, a metatarsal; the last segment is the one
        the next joint hangs from."""
        out, src, m = [], self.source, self.mapping
        for side in ("Left", "Right"):
            for upper, lower in (("Shoulder", "Arm"), ("Arm", "ForeArm"), ("ForeArm", "Hand"),
                                 ("UpLeg", "Leg"), ("Leg", "Foot"), ("Foot", "Toe")):
                a, j = m.get(side + upper), m.get(side + lower)
                if a is None or j is None:
                    continue
                up = ancestors(src.parents, j)
                if a in up and up[up.index(a) + 1:]:
                    out.append((side + upper, int(a), [int(k) for k in up[up.index(a) + 1:]], int(j)))
        return out

    def limb_twists(self, clip: Clip, G=None) -> list[tuple[str, int, list[int], int]]:
        """The :meth:`limb_chains` whose twist is their last segment's in ``clip`` (on the
        source rig): where the next joint (knee, elbow, wrist) follows the last segment's
        twist about the limb, as on Daz (lShin inherits lThighTwist), not the first's (a
        twist helper whose turn the next joint undoes). Decided on the clip's frames: the next
        joint's twist about the limb, read from the first segment, moves with the segments'
        twist where it follows the last (slope 1, 0 from the last), not where it undoes it
        (0, and -1 from the last). Chains whose segments do not twist are left out. ``G``: the
        clip's global rotations when the caller has them (a turn of the whole clip changes nothing)."""
        chains = self.limb_chains()
        if not chains:
            return []
        if G is None:
            G, _ = fk(clip.rotations, clip.positions, self.source.parents)
        ref = self.source_ref
        out = []

        def signed_twist(q, axis):
            t = quat.twist(quat.abs_w(q), axis)
            return 2.0 * np.arctan2(t[..., 1:] @ axis, t[..., 0])

        follow = {}                       # a joint whose own limb is read from its last segment
        for n, a, segs, c in reversed(chains):   # hands and feet first
            cc = follow.get(c, c)                 # the next joint as it is carried onto LaFAN1
            dp, dd, dc = (quat.mul_inv(G[:, k], ref[k]) for k in (a, segs[-1], cc))
            axis = np.asarray(CANONICAL[n])
            seg = signed_twist(quat.inv_mul(dp, dd), axis)
            if np.ptp(seg) < np.radians(0.5):
                continue        # a twist that does not change (one frame, a held twist): nothing to tell the two apart
            tp, td = (signed_twist(quat.inv_mul(x, dc), axis) for x in (dp, dd))
            sc = seg - seg.mean()
            # the next joint follows the last segment: its twist from the first one moves with
            # the segments' (+1), from the last one not (0); a helper it undoes: 0 and -1. Only
            # clear evidence counts (a tie left it to float noise, found by review)
            if abs(np.mean(sc * (td - td.mean()))) < 0.5 * abs(np.mean(sc * (tp - tp.mean()))):
                out.append((n, a, segs, c))
                follow[a] = segs[-1]
        return out[::-1]

    def limb_segments(self) -> set[int]:
        """Unmapped rig joints inside a limb bone, between two mapped joints (:meth:`limb_chains`):
        a limb bone is rigid, so on the way back they keep their reference rotation relative
        to the joint above them (:func:`..carryback.onto_rig` gives them their twist between
        keys). A share of the next joint's rotation, as the spine's extra joints take, bent
        the thigh in its middle and moved the knee: the foot 14-20 cm off and the fill refused."""
        return {k for _, _, segs, _ in self.limb_chains() for k in segs}

    def lafan1_parent(self, name: str) -> str | None:
        """The nearest LaFAN1 ancestor of ``name`` that the map drives."""
        tgt = self.target
        p = tgt.parents[tgt.index(name)]
        while p >= 0 and self.mapping.get(tgt.names[p]) is None:
            p = tgt.parents[p]
        return tgt.names[p] if p >= 0 else None

    def _chains(self, pose, where: str) -> None:
        """Mapped joints whose LaFAN1 parent is not among their ancestors on the rig (feet
        or hands parented to the root or a control bone): from_lafan1 places them through
        global transforms, keeping their offset from that parent in the calibration pose.
        Also the per-joint proportion bounds that :func:`check_output` allows."""
        src, tgt, m = self.source, self.target, self.mapping
        G, P = fk(np.asarray(pose, float), src.offsets, src.parents)
        _, TP = fk(local_from_global_rotations(self.target_ref, tgt.parents), tgt.offsets, tgt.parents)
        tm = {n: i for i, n in enumerate(tgt.names)}
        low = [tm[n] for n in ("LeftFoot", "RightFoot", "LeftToe", "RightToe")]
        self.body_height = float(TP[tm["Head"], 1] - TP[low, 1].min())
        mid_s = 0.5 * (P[m["LeftUpLeg"]] + P[m["RightUpLeg"]])
        mid_t = 0.5 * (TP[tm["LeftUpLeg"]] + TP[tm["RightUpLeg"]])
        self.bounds = {"Hips": float(self.scale * np.linalg.norm(P[m["Hips"]] - mid_s) + np.linalg.norm(TP[tm["Hips"]] - mid_t))}
        self.placements = []
        for n, j in m.items():
            if j is None or n == "Hips":
                continue
            pn = self.lafan1_parent(n)
            a = m[pn]
            ls = self.scale * float(np.linalg.norm(P[j] - P[a]))
            lt = float(np.linalg.norm(TP[tm[n]] - TP[tm[pn]]))
            self.bounds[n] = self.bounds[pn] + abs(ls - lt)  # bones of other lengths: positions differ by that much
            anc, k = set(), src.parents[j]
            while k >= 0:
                anc.add(int(k))
                k = src.parents[k]
            if a in anc:
                continue
            if src.channels is not None and not any(c.lower().endswith("position") for c in src.channels[j]):
                raise RigMapError(f"{where}: joint {src.names[j]!r} (LaFAN1 {n}) is not below {src.names[a]!r} ({pn}) on this rig "
                                  f"and has no position channels in the BVH, so it cannot follow the {pn}: give it "
                                  "position channels, or map it onto a joint of the chain")
            self.placements.append((int(j), int(a), quat.inv_rotate(G[a], P[j] - P[a])))
        if self.placements:
            self.notes.append("not a parent chain: " + ", ".join(
                f"{src.names[j]} placed from {src.names[a]}" for j, a, _ in self.placements))

    def _y_up_pose(self, pose):
        """A reference pose standing along +Z (a Z-up rig) turned Y up (``upaxis``)."""
        m, src = self.mapping, self.source
        q = upaxis.pose_up_rotation(pose, src.offsets, src.parents, m["Hips"], m["Head"])
        return pose if q is None else upaxis.turn_roots(pose, src.offsets, src.parents, q)[0]

    def _stands_y_up(self, pose) -> bool:
        m, src = self.mapping, self.source
        up = upaxis.up_directions(np.asarray(pose)[None], src.offsets[None], src.parents, m["Hips"], m["Head"])[0]
        return bool(up[1] > np.sqrt(0.5))

    def up_rotation(self, clip: Clip):
        """The world rotation that turns a clip on the source rig Y up (Z-up motion), or None."""
        return upaxis.clip_up_rotation(clip, self.mapping["Hips"], self.mapping["Head"])

    def _foot_forward(self, g: np.ndarray, p: np.ndarray, side: str) -> np.ndarray | None:
        """Ankle to toe of one mapped foot in world space (the mapped toe, else the foot's
        first child joint or End Site), or None."""
        src, m = self.source, self.mapping
        f = m[side + "Foot"]
        t = m.get(side + "Toe")
        if t is not None:
            return p[t] - p[f]
        kids = src.children(f)
        if kids:
            return p[kids[0]] - p[f]
        ends = src.end_sites.get(f) if src.end_sites else None
        return quat.rotate(g[f], np.asarray(ends[0], float)) if ends else None

    def _check_sides(self, pose, where: str) -> None:
        """Refuse a map that puts LaFAN1's left limbs on the body's right: left is up x forward,
        up from the hips to the head, forward the way the feet point, in the standing pose.
        Without a foot direction there is nothing to check against."""
        src, m = self.source, self.mapping
        g, p = fk(np.asarray(pose, float), src.offsets, src.parents)
        up = p[m["Head"]] - p[m["Hips"]]
        up = up / (np.linalg.norm(up) + 1e-12)
        fw = [self._foot_forward(g, p, s) for s in ("Left", "Right")]
        if any(f is None for f in fw):
            return
        fwd = sum(fw)
        fwd = fwd - (fwd @ up) * up
        legs = p[m["LeftUpLeg"]] - p[m["RightUpLeg"]]
        if np.linalg.norm(fwd) < 0.2 * (np.linalg.norm(fw[0]) + np.linalg.norm(fw[1])) / 2:
            return                          # the feet do not point one way: no forward to trust
        left = np.cross(up, fwd / np.linalg.norm(fwd))
        wrong = []
        for a, b in (("LeftUpLeg", "RightUpLeg"), ("LeftArm", "RightArm"), ("LeftHand", "RightHand")):
            if m.get(a) is None or m.get(b) is None:
                continue
            d = float((p[m[a]] - p[m[b]]) @ left)
            if d < -0.02 * np.linalg.norm(legs + 1e-12) - 1e-9:
                wrong.append(f"{a} {src.names[m[a]]!r} is right of {b} {src.names[m[b]]!r}")
        if wrong:
            raise RigMapError(f"{where}: the rig map ({self.preset}) has left and right swapped: " + "; ".join(wrong)
                              + " (left = up x forward, the feet pointing forward, in the standing pose). "
                              "Check it with `usdinbetween rigmap FILE` and swap the sides in the map")

    def _plausible(self, pose) -> bool:
        m = self.mapping
        _, p = fk(np.asarray(pose, float), self.source.offsets, self.source.parents)
        up = p[m["Head"]] - p[m["Hips"]]
        legs = [p[m[s + "Foot"]] - p[m[s + "UpLeg"]] for s in ("Left", "Right")]
        nu = np.linalg.norm(up)
        return nu > 0 and all(np.dot(l, up) / (np.linalg.norm(l) * nu + 1e-12) < -0.5 for l in legs)

    # ----------------------------------------------------------------- transfer
    def _root_translation(self, G: np.ndarray, offsets, parents, m: dict, mid_world: np.ndarray,
                          hips: int, parent_pos=None, parent_rot=None) -> np.ndarray:
        """Hips translation (local to its parent) that puts the hip-joint midpoint at ``mid_world``."""
        local = local_from_global_rotations(G, parents)
        pos = np.broadcast_to(offsets, G.shape[:-1] + (3,)).copy()
        pos[:, hips] = 0.0
        if hips != 0:
            pos[:, 0] = 0.0
        _, gp = fk(local, pos, parents)
        mid_rel = 0.5 * (gp[:, m["LeftUpLeg"]] + gp[:, m["RightUpLeg"]]) - gp[:, hips]
        hips_world = mid_world - mid_rel
        if hips == 0:
            return hips_world
        return quat.inv_rotate(parent_rot, hips_world - parent_pos)

    def to_lafan1(self, clip: Clip) -> Clip:
        """The clip on the LaFAN1 skeleton (cm, same fps and keys; a Z-up clip turned Y up)."""
        self._check_clip(clip)
        if self.turned is not None or self.rest_carry is not None:
            out = self._unturn(clip) if self.turned is not None else restcarry.to_lafan1(self.rest_carry, clip, self.target)
            q = upaxis.clip_up_rotation(out, 0, self.target.index("Head"))
            return out if q is None else upaxis.turn_clip(out, q)
        q = self.up_rotation(clip)
        if q is not None:
            clip = upaxis.turn_clip(clip, q)
        Gs, Ps = fk(clip.rotations, clip.positions, self.source.parents)
        T = clip.num_frames
        deltas = {tj: quat.mul_inv(Gs[:, sj], self.source_ref[sj])
                  for tj, sj in ((self.target.index(n), s) for n, s in self.mapping.items()) if sj is not None}
        tgt = self.target
        for n, a, segs, _ in self.limb_twists(clip, Gs):
            # the limb's twist about its own axis is its last segment's where the next joint
            # follows that one (Daz lThighTwist, whose twist the shin inherits): the first
            # segment's alone left that twist to the knee, elbow and wrist (a Daz rig with
            # its twist on the twist bones: the fill 6 cm mean, 35 cm max from LaFAN1's)
            tj = tgt.index(n)
            d = quat.mul_inv(Gs[:, segs[-1]], self.source_ref[segs[-1]])
            deltas[tj] = quat.mul(deltas[tj], quat.twist(quat.inv_mul(deltas[tj], d), CANONICAL[n]))
        G = _transfer(deltas, self.target_ref, tgt.parents, tgt.rest_rotations, T)
        m = self.mapping
        mid = 0.5 * (Ps[:, m["LeftUpLeg"]] + Ps[:, m["RightUpLeg"]]) * self.scale
        tmap = {n: i for i, n in enumerate(tgt.names)}
        root = self._root_translation(G, tgt.offsets, tgt.parents, tmap, mid, 0)
        out = Clip.from_root(tgt, quat.unroll(local_from_global_rotations(G, tgt.parents)), root, fps=clip.fps,
                             keys=clip.keys.copy(), name=clip.name, source=clip.source, meta=dict(clip.meta))
        return out

    def from_lafan1(self, clip: Clip, like: Clip | None = None) -> Clip:
        """A LaFAN1 clip carried back onto the source rig. ``like`` (a clip on the
        source rig) supplies the translations of joints above the hips and of animated
        non-root joints (its first frame), when given, and the up axis: a Z-up ``like``
        gets a Z-up result."""
        if not clip.skeleton.same_topology(self.target):
            raise InputError(f"{clip.source or 'clip'}: from_lafan1 needs a clip on the LaFAN1 skeleton")
        if self.rest_carry is not None:
            if like is not None and like.skeleton.same_topology(self.source):
                q = upaxis.clip_up_rotation(restcarry.to_lafan1(self.rest_carry, like, self.target), 0,
                                            self.target.index("Head"))
                if q is not None:
                    clip = upaxis.turn_clip(clip, quat.inv(q))
            return restcarry.from_lafan1(self.rest_carry, clip, self.source, like)
        if self.turned is not None:
            R, s = self.turned
            if like is not None and like.skeleton.same_topology(self.source):
                q = upaxis.clip_up_rotation(self._unturn(like), 0, self.target.index("Head"))
                if q is not None:
                    clip = upaxis.turn_clip(clip, quat.inv(q))
            c = Clip.from_root(self.target, clip.rotations, clip.positions[:, 0] * s, fps=clip.fps, keys=clip.keys.copy(),
                               name=clip.name, source=clip.source, meta=dict(clip.meta))
            c = upaxis.rebase_bones(c, R)
            pos = np.repeat(self.source.offsets[None], c.num_frames, axis=0)
            pos[:, 0] = c.positions[:, 0]
            return Clip(self.source, c.rotations, pos, fps=clip.fps, keys=clip.keys.copy(), name=clip.name,
                        source=clip.source, meta=dict(clip.meta))
        q = None
        if like is not None and like.skeleton.same_topology(self.source):
            q = self.up_rotation(like)
            if q is not None:
                like = upaxis.turn_clip(like, q)
        src = self.source
        T = clip.num_frames
        Gt, Pt = fk(clip.rotations, clip.positions, self.target.parents)
        deltas = {sj: quat.mul_inv(Gt[:, self.target.index(n)], self.target_ref[self.target.index(n)])
                  for n, sj in self.mapping.items() if sj is not None}
        G = _transfer(deltas, self.source_ref, src.parents, src.rest_rotations, T, self.hip_helpers() | self.limb_segments())
        local = quat.unroll(local_from_global_rotations(G, src.parents))
        pos = np.repeat(src.offsets[None], T, axis=0)
        if like is not None and like.skeleton.same_topology(src):
            pos[:] = like.positions[:1]
        hips = self.mapping["Hips"]
        tm = {n: i for i, n in enumerate(self.target.names)}
        mid = 0.5 * (Pt[:, tm["LeftUpLeg"]] + Pt[:, tm["RightUpLeg"]]) / self.scale
        if hips == 0:
            pos[:, 0] = self._root_translation(G, src.offsets, src.parents, self.mapping, mid, 0)
        else:
            p = src.parents[hips]
            pg, pp = fk(local, pos, src.parents)
            pos[:, hips] = self._root_translation(G, src.offsets, src.parents, self.mapping, mid, hips, pp[:, p], pg[:, p])
        for j, a, r in self.placements:  # joints whose LaFAN1 parent is not their parent here
            gr, gp = fk(local, pos, src.parents)
            want = gp[:, a] + quat.rotate(gr[:, a], r)
            p = src.parents[j]
            pos[:, j] = want if p < 0 else quat.inv_rotate(gr[:, p], want - gp[:, p])
        if q is not None:
            local, pos = upaxis.turn_roots(local, pos, src.parents, quat.inv(q))
        return Clip(src, local, pos, fps=clip.fps, keys=clip.keys.copy(), name=clip.name, source=clip.source, meta=dict(clip.meta))

    def _check_clip(self, clip: Clip) -> None:
        if clip.skeleton.names != self.source.names:
            raise InputError(f"{clip.source or 'clip'}: the clip's joints do not match the rig map's source skeleton")
        clip.check_finite()

    # ----------------------------------------------------------------- reports
    def correspondence(self) -> list[tuple[str, str | None]]:
        return [(n, self.source.names[s] if s is not None else None) for n, s in self.mapping.items()]

    def describe(self) -> str:
        lines = [f"rig map: preset {self.preset}, root scale {self.scale:.4f} (LaFAN1 leg / source leg)"]
        mapped = {s for s in self.mapping.values() if s is not None}
        for n, s in self.correspondence():
            lines.append(f"  {n:<14} <- {s if s else '(absent: interpolated)'}")
        extras = [self.source.names[j] for j in range(len(self.source)) if j not in mapped]
        if extras:
            lines.append(f"  extra source joints (follow their neighbours): {', '.join(extras)}")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)

    def detail(self) -> dict[str, tuple[float | None, str]]:
        """LaFAN1 joint -> (confidence or None, reason)."""
        if self.structure is not None:
            return {n: (jm.confidence, jm.reason) for n, jm in self.structure.detail.items()}
        how = ("given by the map" if self.preset.startswith("json") else
               "the file's VRM humanoid bones" if self.preset == "humanoid" else f"joint names of preset {self.preset}")
        return {n: (None, how if s is not None else "not mapped: interpolated") for n, s in self.correspondence()}

    def skipped(self) -> dict[str, str]:
        """Source joints left unmapped -> why."""
        if self.structure is not None:
            return {self.source.names[j]: why for j, why in self.structure.skipped.items()}
        mapped = {s for s in self.mapping.values() if s is not None}
        return {n: "not in the map: follows its neighbours" for j, n in enumerate(self.source.names) if j not in mapped}

    def table(self) -> str:
        """The map as a table (LaFAN1 joint, rig joint, confidence, reason) and the skipped joints."""
        d = self.detail()
        w = max([len(s or "-") for _, s in self.correspondence()] + [9])
        lines = [f"rig map: {self.preset}; root scale {self.scale:.4f} (LaFAN1 leg / rig leg)",
                 f"  {'LaFAN1':<14} {'rig joint':<{w}} {'conf':>4}  reason"]
        for n, s in self.correspondence():
            c, why = d[n]
            lines.append(f"  {n:<14} {s or '-':<{w}} {'' if c is None else f'{c:.2f}':>4}  {why}")
        sk = self.skipped()
        if sk:
            lines.append(f"  skipped ({len(sk)}):")
            groups: dict[str, list[str]] = {}
            for n, why in sk.items():
                groups.setdefault(why, []).append(n)
            for why, ns in groups.items():
                lines.append(f"    {', '.join(ns[:12])}{' ...' if len(ns) > 12 else ''}: {why}")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)

    def to_json(self) -> dict:
        """The editable map ``{"joints": {LaFAN1: rig joint or null}}`` that --rig-map takes,
        with the confidence and reason of each joint and the skipped joints beside it."""
        d = self.detail()
        return {"preset": self.preset, "joints": {n: s for n, s in self.correspondence()},
                "confidence": {n: d[n][0] for n in d}, "reason": {n: d[n][1] for n in d}, "skipped": self.skipped()}


def check_output(rm: RigMap, out: Clip, lafan: Clip, where: str = "", tolerance: float = 0.05) -> float:
    """Compare the mapped joints' world positions of ``out`` (on the rig, scaled onto
    LaFAN1) with ``lafan`` (the clip it was made from); raise RigMapError when one is off by
    more than the rigs' proportion difference along its chain plus ``tolerance`` x body
    height. Returns the worst excess (fraction of body height, <= tolerance)."""
    if not out.skeleton.same_topology(rm.source) or not lafan.skeleton.same_topology(rm.target) or out.num_frames != lafan.num_frames:
        raise RigMapError(f"{where or 'output'}: the clip to check is not the rig map's source clip of the same length")
    names = [n for n, j in rm.mapping.items() if j is not None]
    src = np.array([rm.mapping[n] for n in names])
    tgt = np.array([rm.target.index(n) for n in names])
    _, pl = fk(lafan.rotations, lafan.positions, rm.target.parents)
    if rm.rest_carry is not None:            # LaFAN1's joints, checked on LaFAN1, as carried (cm, Y up)
        on = rm.to_lafan1(out)
        _, ps = fk(on.rotations, on.positions, rm.target.parents)
        err = np.linalg.norm(ps[:, tgt] - pl[:, tgt], axis=-1)
        allow = np.zeros(len(names))
    else:
        scale = rm.scale
        if rm.turned is not None:            # compared as it was carried: on LaFAN1's axes, in cm, Y up
            out, scale = rm._unturn(out), 1.0
            q = upaxis.clip_up_rotation(out, 0, rm.target.index("Head"))
        else:
            q = rm.up_rotation(out)          # a Z-up rig's clip is compared turned Y up, as it was mapped
        if q is not None:
            out = upaxis.turn_clip(out, q)
        _, ps = fk(out.rotations, out.positions, rm.source.parents)
        err = np.linalg.norm(ps[:, src] * scale - pl[:, tgt], axis=-1)  # (T, K)
        allow = np.array([rm.bounds.get(n, 0.0) for n in names])
    H = rm.body_height or 1.0
    excess = (err - allow[None]) / H
    t, k = np.unravel_index(int(np.argmax(excess)), excess.shape)
    if excess[t, k] > tolerance:
        raise RigMapError(f"{where or 'output'}: after carrying the result back onto the rig, joint {rm.source.names[src[k]]!r} "
                          f"(LaFAN1 {names[k]}) is {err[t, k]:.1f} cm from the model's pose at frame {t} "
                          f"({100 * err[t, k] / H:.0f}% of body height); the rig map is wrong for this rig. "
                          "Check it with `usdinbetween rigmap FILE` and pass a corrected one with --rig-map")
    return float(max(excess.max(), 0.0))
