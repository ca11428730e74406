"""Joint-name matching: presets (JSON data) chosen by joint names, and automatic
matching by normalised names when no preset fits."""
from __future__ import annotations

import json
import re
from functools import lru_cache
from importlib import resources

from ..errors import RigMapError

# A joint or End Site name that marks where a chain ends, not a joint of the body (Mixamo's
# HeadTop_End, 3ds Max's ... Nub, a "_tip" or "_top")
END_MARKER = re.compile(r"(end|nub|top|tip|site)$", re.I)

# The LaFAN1 joints a rig must have to be mapped at all (interchange.md §3.3).
REQUIRED = ["Hips", "Head", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot",
            "LeftArm", "LeftForeArm", "LeftHand", "RightArm", "RightForeArm", "RightHand"]
SPINE = ["Spine", "Spine1", "Spine2"]


def normalize(name: str) -> str:
    """Case-insensitive, separator-free form of a joint name; namespaces and DAG paths
    (``ns:joint``, ``a|b``, ``a/b``) keep only their last part."""
    last = re.split(r"[|/]", name)[-1]
    return re.sub(r"[^a-z0-9]", "", last.lower())


def _strip(name: str, prefixes) -> str:
    n = normalize(name)
    for p in prefixes:
        n2 = re.sub("^" + p, "", n)
        if n2 != n:
            return n2
    # Namespace-qualified names (mixamorig:Hips): also try the part after ':'.
    return n


def _name_forms(name: str, prefixes) -> set[str]:
    forms = {normalize(name), _strip(name, prefixes)}
    if ":" in name:
        forms.add(normalize(name.split(":")[-1]))
    return forms


@lru_cache(maxsize=None)
def preset_names() -> tuple[str, ...]:
    files = resources.files("usdinbetween.interchange.rigmap").joinpath("presets")
    return tuple(sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".json")))


@lru_cache(maxsize=None)
def _load_preset_text(name: str) -> str:
    return resources.files("usdinbetween.interchange.rigmap").joinpath(f"presets/{name}.json").read_text()


def load_preset(name: str) -> dict:
    if name not in preset_names():
        raise RigMapError(f"unknown rig preset {name!r}; known presets: {', '.join(preset_names())} (or pass a JSON map file)")
    return json.loads(_load_preset_text(name))


def match_preset(preset: dict, joint_names: list[str]) -> dict[str, int | None]:
    """LaFAN1 joint -> source joint index for one preset (None when unmapped)."""
    prefixes = [p.lower() for p in preset.get("strip_prefixes", [])]
    lookup: dict[str, int] = {}
    for i, n in enumerate(joint_names):
        for f in _name_forms(n, prefixes):
            lookup.setdefault(f, i)
    out = {}
    for lafan, candidates in preset["joints"].items():
        out[lafan] = None
        for c in candidates:
            key = normalize(c)
            if key in lookup:
                out[lafan] = lookup[key]
                break
    return out


def missing_required(mapping: dict[str, int | None]) -> list[str]:
    miss = [j for j in REQUIRED if mapping.get(j) is None]
    if all(mapping.get(s) is None for s in SPINE):
        miss.append("Spine (any of Spine/Spine1/Spine2)")
    return miss


def choose_preset(joint_names: list[str]) -> tuple[str, dict[str, int | None]]:
    """The preset matching the most LaFAN1 joints (all required ones present)."""
    best = None
    normalized = {normalize(n) for n in joint_names}
    for name in preset_names():
        p = load_preset(name)
        if any(normalize(a) in normalized for a in p.get("absent", [])):
            continue
        m = match_preset(p, joint_names)
        if missing_required(m):
            continue
        score = sum(v is not None for v in m.values())
        if len(set(v for v in m.values() if v is not None)) < score:
            continue  # two LaFAN1 joints on one source joint: not this rig
        if best is None or score > best[0]:
            best = (score, name, m)
    if best is None:
        return "", {}
    return best[1], best[2]


# Automatic matching: keyword rules on normalised names, for rigs no preset knows.
_AUTO = {
    "Hips": ["hips", "pelvis", "hip", "root"],
    "UpLeg": ["upleg", "upperleg", "thigh", "femur", "hip"],
    "Leg": ["leg", "lowerleg", "calf", "shin", "knee", "tibia"],
    "Foot": ["foot", "ankle"],
    "Toe": ["toebase", "toe", "toes", "ball"],
    "Shoulder": ["shoulder", "clavicle", "collar"],
    "Arm": ["arm", "upperarm", "humerus"],
    "ForeArm": ["forearm", "lowerarm", "elbow", "radius"],
    "Hand": ["hand", "wrist"],
    "Neck": ["neck"],
    "Head": ["head"],
}


def _side(raw: str) -> str | None:
    n = re.sub(r"[^a-z0-9]+", "_", re.split(r"[|/:]", raw)[-1].lower()).strip("_")
    toks = n.split("_")
    if "left" in n or "l" in toks or n.startswith("l_") or n.endswith("_l"):
        return "Left"
    if "right" in n or "r" in toks or n.startswith("r_") or n.endswith("_r"):
        return "Right"
    if re.match(r"^l[a-z]", n) and not n.startswith(("leg", "low")):
        return "Left"
    if re.match(r"^r[a-z]", n) and not n.startswith(("root", "rad")):
        return "Right"
    return None


_NOISE = ("jnt", "joint", "bone", "bn", "def", "jj", "grp", "ctrl", "bind")


def _core(raw: str) -> str:
    n = re.sub(r"[^a-z0-9]+", "_", re.split(r"[|/:]", raw)[-1].lower()).strip("_")
    n = "_".join(t for t in n.split("_") if t not in _NOISE)
    n = re.sub(r"(^|_)(left|right|l|r)(_|$)", "_", n)
    n = re.sub(r"left|right", "", n)
    return re.sub(r"[^a-z0-9]", "", n)


def auto_match(joint_names: list[str], parents) -> dict[str, int | None]:
    """Match by normalised names and hierarchy: side from l/r/left/right tokens,
    limb part from keywords, spine joints = the chain between hips and neck."""
    out: dict[str, int | None] = {j: None for j in load_preset("lafan1")["joints"]}
    cores = [_core(n) for n in joint_names]
    sides = [_side(n) for n in joint_names]
    # exact keyword match, most specific keywords first
    for part in ["ForeArm", "UpLeg", "Toe", "Shoulder", "Hand", "Foot", "Leg", "Arm"]:
        for side in ("Left", "Right"):
            key = side + part
            for i, c in enumerate(cores):
                if sides[i] != side or i in out.values():
                    continue
                if c in _AUTO[part] or re.sub(r"\d+$", "", c) in _AUTO[part]:
                    out[key] = i
                    break
    for part in ("Hips", "Neck", "Head"):
        hit = next((i for kw in _AUTO[part] for i, c in enumerate(cores)
                    if sides[i] is None and i not in out.values() and re.sub(r"\d+$", "", c) == kw), None)
        out[part] = hit
    # spine chain: ancestors of the neck (or of the shoulders) below the hips
    top = out["Neck"] if out["Neck"] is not None else out.get("LeftShoulder") or out.get("LeftArm")
    if top is not None and out["Hips"] is not None:
        chain = []
        j = parents[top]
        while j >= 0 and j != out["Hips"]:
            chain.append(j)
            j = parents[j]
        if j == out["Hips"]:
            chain = chain[::-1]
            if out["Neck"] is None:
                chain = chain[:-1] if len(chain) > 1 else chain
            if len(chain) >= 3:
                picks = [chain[0], chain[len(chain) // 2], chain[-1]]
            else:
                picks = chain + [None] * (3 - len(chain))
                if len(chain) == 2:
                    picks = [chain[0], None, chain[1]]
            for s, p in zip(SPINE, picks):
                out[s] = p
    return out


def map_from_json(data: dict, joint_names: list[str], source: str = "map") -> dict[str, int | None]:
    """A user JSON map: {"joints": {"Hips": "pelvis", ...}} (values: a name, a list of
    candidate names, or null). Every named joint must exist in the rig."""
    joints = data.get("joints", data) if isinstance(data, dict) else data
    if not isinstance(joints, dict) or not all(v is None or isinstance(v, str) or
                                               (isinstance(v, list) and all(isinstance(x, str) for x in v))
                                               for v in joints.values()):
        raise RigMapError(f"{source}: a rig map is a JSON object {{\"joints\": {{\"Hips\": \"<your hips>\", ...}}}} "
                          f"(values: a joint name, a list of names, or null)")
    lafan = load_preset("lafan1")["joints"]
    unknown = [k for k in joints if k not in lafan]
    if unknown:
        raise RigMapError(f"{source}: {unknown} are not LaFAN1 joints (expected some of {list(lafan)})")
    out = {j: None for j in lafan}
    for k, v in joints.items():
        if v is None:
            continue
        names = [v] if isinstance(v, str) else list(v)
        hit = next((n for n in names if n in joint_names), None)
        if hit is None:
            raise RigMapError(f"{source}: LaFAN1 joint {k!r} is mapped to {v!r}, which the rig does not have")
        out[k] = joint_names.index(hit)
    return out
