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

from .. import quat
from ..clip import Clip
from ..errors import InputError, RigMapError
from ..kinematics import fk, local_from_global_rotations
from ..skeleton import Skeleton, lafan1
from . import names as nm
from .reference import globals_from_axes, reference_globals

LAFAN1_JOINTS = lafan1().names


def _leg_length(gpos: np.ndarray, m: dict) -> float:
    sides = []
    for s in ("Left", "Right"):
        hip, knee, ankle = (gpos[m[s + p]] for p in ("UpLeg", "Leg", "Foot"))
        sides.append(np.linalg.norm(knee - hip) + np.linalg.norm(ankle - knee))
    return float(np.mean(sides))


def _absorb_plan(parents, mapped: np.ndarray):
    """For each unmapped joint: (ancestor, descendant, fraction) for slerping deltas, or
    (ancestor, None, 0) to follow the ancestor, or None for joints above every mapped one."""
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
        if len(found) == 1:
            d, steps_down = found[0]
            plan[j] = (int(a), int(d), steps_up / (steps_up + steps_down))
        else:
            plan[j] = (int(a), None, 0.0)
    return plan


def _transfer(deltas_known: dict[int, np.ndarray], ref: np.ndarray, parents, rest_local: np.ndarray, T: int) -> np.ndarray:
    """Global rotations (T, J, 4) on one rig from the deltas of its mapped joints."""
    J = len(parents)
    mapped = np.zeros(J, bool)
    mapped[list(deltas_known)] = True
    plan = _absorb_plan(parents, mapped)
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
        if rig is None or rig == "auto":
            pname, mapping = nm.choose_preset(names)
            if pname:
                preset_data = nm.load_preset(pname)
            else:
                pname, mapping = "auto", nm.auto_match(names, skeleton.parents)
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
        rm = cls(source=skeleton, mapping=mapping, preset=pname)
        rm._calibrate(preset_data, calibration_pose, where)
        return rm

    def _calibrate(self, preset: dict, calibration_pose, where: str) -> None:
        tgt = self.target
        lafan = nm.load_preset("lafan1")
        tg = globals_from_axes(tgt.names, lafan["calibration"]["axes"])
        tmap = {n: i for i, n in enumerate(tgt.names)}
        self.target_ref = reference_globals(tgt.offsets, tgt.parents, local_from_global_rotations(tg, tgt.parents), tmap)
        src = self.source
        calib = preset.get("calibration", "rest")
        candidates = []  # (pose, note): the first standing one is used
        if isinstance(calib, dict) and "axes" in calib:
            candidates.append((local_from_global_rotations(globals_from_axes(src.names, calib["axes"]), src.parents), "preset axes"))
        if "calibration_pose" in preset:
            pose = src.rest_rotations.copy()
            for n, q in preset["calibration_pose"].items():
                if n in src.names:
                    pose[src.index(n)] = q
            candidates.append((pose, f"preset pose ({preset.get('calibration_source', 'stored')})"))
        candidates.append((src.rest_rotations, "rest pose"))
        if calibration_pose is not None:
            candidates.append((np.asarray(calibration_pose, float), "first frame of the clip"))
        pose = next((p for p, note in candidates if self._plausible(p) and not self.notes.append(f"calibrated on the {note}")), None)
        if pose is None:
            raise RigMapError(f"{where}: none of the rig's reference poses ({', '.join(n for _, n in candidates)}) is a standing pose "
                              "(legs pointing down); give a standing 'calibration_pose' in a JSON map, or convert a clip that starts standing")
        self.source_ref = reference_globals(src.offsets, src.parents, pose, self.mapping, src.end_sites)
        _, sp = fk(pose, src.offsets, src.parents)
        _, tp = fk(quat.identity((len(tgt),)), tgt.offsets, tgt.parents)
        self.scale = _leg_length(tp, tmap) / _leg_length(sp, self.mapping)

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
        """The clip on the LaFAN1 skeleton (cm, same fps and keys)."""
        self._check_clip(clip)
        Gs, Ps = fk(clip.rotations, clip.positions, self.source.parents)
        T = clip.num_frames
        deltas = {tj: quat.mul_inv(Gs[:, sj], self.source_ref[sj])
                  for tj, sj in ((self.target.index(n), s) for n, s in self.mapping.items()) if sj is not None}
        tgt = self.target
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
        non-root joints (its first frame), when given."""
        if not clip.skeleton.same_topology(self.target):
            raise InputError(f"{clip.source or 'clip'}: from_lafan1 needs a clip on the LaFAN1 skeleton")
        src = self.source
        T = clip.num_frames
        Gt, Pt = fk(clip.rotations, clip.positions, self.target.parents)
        deltas = {sj: quat.mul_inv(Gt[:, self.target.index(n)], self.target_ref[self.target.index(n)])
                  for n, sj in self.mapping.items() if sj is not None}
        G = _transfer(deltas, self.source_ref, src.parents, src.rest_rotations, T)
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

    def to_json(self) -> dict:
        return {"preset": self.preset, "joints": {n: s for n, s in self.correspondence()}}
