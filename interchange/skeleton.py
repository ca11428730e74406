"""The Skeleton type and the LaFAN1 skeleton shipped as package data."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources

import numpy as np

from .errors import InputError


@dataclass
class Skeleton:
    """A joint hierarchy. Parents come before children (``parents[0] == -1``).

    ``offsets`` are the local bone translations (J, 3) in ``units``; ``rest_rotations``
    (J, 4, w-first) the local rotations of the rig's rest pose (identity for BVH).
    ``end_sites`` maps a joint index to the offsets of its BVH End Site children, kept so
    that a BVH written back keeps them. ``bind_rotations`` (J, 4), where the file has one that
    is not its rest pose: the local rotations of the pose the rig was skinned in (USD
    ``bindTransforms``); the rig map calibrates on it before the rest pose. ``humanoid``, where
    the file declares its humanoid bones (VRM): LaFAN1 joint -> joint index, the rig map's map.
    """

    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    rest_rotations: np.ndarray | None = None
    units: str = "centimeters"
    up_axis: str = "Y"
    name: str = ""
    end_sites: dict[int, list[np.ndarray]] = field(default_factory=dict)
    channels: list[list[str]] | None = None  # BVH channel names per joint, when read from BVH
    bind_rotations: np.ndarray | None = None
    humanoid: dict | None = None   # LaFAN1 joint -> joint index, as the file declares it (VRM humanoid bones)

    def __post_init__(self):
        self.names = list(self.names)
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.offsets = np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3)
        n = len(self.names)
        if self.parents.shape != (n,) or self.offsets.shape != (n, 3):
            raise InputError(f"skeleton {self.name or ''}: {n} names but parents {self.parents.shape} and offsets {self.offsets.shape}")
        if len(set(self.names)) != n:
            dup = sorted({x for x in self.names if self.names.count(x) > 1})
            raise InputError(f"skeleton {self.name or ''}: duplicate joint names {dup}")
        for j, p in enumerate(self.parents):
            if (j == 0 and p != -1) or (j > 0 and not (0 <= p < j)):
                raise InputError(f"skeleton {self.name or ''}: joint {self.names[j]!r} has parent index {p}; parents must come before children")
        if self.rest_rotations is None:
            self.rest_rotations = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self.rest_rotations = np.asarray(self.rest_rotations, dtype=np.float64).reshape(n, 4)
        if self.bind_rotations is not None:
            self.bind_rotations = np.asarray(self.bind_rotations, dtype=np.float64).reshape(n, 4)

    def __len__(self) -> int:
        return len(self.names)

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(f"skeleton {self.name or ''} has no joint {name!r}") from None

    def children(self, j: int) -> list[int]:
        return [int(c) for c in np.nonzero(self.parents == j)[0]]

    def same_topology(self, other: "Skeleton") -> bool:
        return self.names == other.names and np.array_equal(self.parents, other.parents)

    def standing_rotations(self) -> np.ndarray:
        """The rest rotations a file written from this skeleton gets: the bind pose where the
        source had one apart from its rest pose (Blender's USD and FBX exports write a frame of
        the animation as the rest; the bind pose is the rig's own), else the rest pose."""
        return self.rest_rotations if self.bind_rotations is None else self.bind_rotations

    def copy(self, **changes) -> "Skeleton":
        d = dict(names=list(self.names), parents=self.parents.copy(), offsets=self.offsets.copy(),
                 rest_rotations=self.rest_rotations.copy(), units=self.units, up_axis=self.up_axis,
                 name=self.name, end_sites={k: [o.copy() for o in v] for k, v in self.end_sites.items()},
                 channels=[list(c) for c in self.channels] if self.channels else None,
                 bind_rotations=None if self.bind_rotations is None else self.bind_rotations.copy(),
                 humanoid=None if self.humanoid is None else dict(self.humanoid))
        d.update(changes)
        return Skeleton(**d)


def ancestors(parents, j: int) -> list[int]:
    """The joints above ``j`` in a parents array, root first (``j`` itself left out)."""
    out, a = [], int(parents[j])
    while a >= 0:
        out.append(a)
        a = int(parents[a])
    return out[::-1]


def moved_subtree(moved, ancestors, children: dict, keep) -> list[int]:
    """The skeleton of a file that lists no bones and only animates them: the nodes under the
    nearest common ancestor of the ``moved`` nodes that lie in the largest tree (by top-most
    ancestor), that ancestor included and each descendant where ``keep(node)`` (not a mesh or
    camera). ``ancestors(n)``: n's ancestors, nearest first; ``children``: node -> child nodes.
    Sorted by node number."""
    trees: dict[int, list] = {}
    for n in moved:
        chain = list(reversed(ancestors(n))) + [n]           # root first
        trees.setdefault(chain[0], []).append(chain)
    chains = max(trees.values(), key=lambda cs: (len(cs), -cs[0][0]))
    k = 0
    while all(len(c) > k and c[k] == chains[0][k] for c in chains):
        k += 1
    root = chains[0][k - 1]
    out, stack = [], [root]
    while stack:
        n = stack.pop()
        if n == root or keep(n):
            out.append(n)
            stack.extend(children.get(n, []))
    return sorted(out)


def descendants(parents, j: int) -> set[int]:
    """Every joint below ``j`` in a parents array (``j`` itself left out)."""
    children = [[] for _ in parents]
    for c, p in enumerate(parents):
        if p >= 0:
            children[p].append(c)
    below, stack = set(), [j]
    while stack:
        for c in children[stack.pop()]:
            below.add(c)
            stack.append(c)
    return below


@lru_cache(maxsize=1)
def _lafan1_json() -> dict:
    text = resources.files("usdinbetween.interchange").joinpath("data/lafan1_skeleton.json").read_text()
    return json.loads(text)


def lafan1() -> Skeleton:
    """The 22-joint LaFAN1 skeleton (cm, Y up, bones along local +X in the zero pose)."""
    d = _lafan1_json()
    return Skeleton(names=d["joints"], parents=d["parents"], offsets=d["offsets"],
                    units=d["units"], up_axis=d["up_axis"], name="LaFAN1")


def lafan1_mismatch(skeleton: Skeleton, rel_tol: float = 0.25, abs_tol_cm: float = 1.0) -> str | None:
    """None when ``skeleton`` is the LaFAN1 skeleton as the model takes it: LaFAN1's joints
    and parents, and every bone's offset within ``rel_tol`` of its length (+ ``abs_tol_cm``)
    of LaFAN1's, so in centimetres with LaFAN1's bone axes. Otherwise why not: a clip with
    LaFAN1's names in metres or inches, or with its bones turned (a Z-up bake), goes through
    a rig map like any other rig instead of reaching the model as it is."""
    ref = lafan1()
    if not skeleton.same_topology(ref):
        return f"not LaFAN1's {ref.num_joints} joints and parents"
    off, ro = np.asarray(skeleton.offsets, dtype=np.float64)[1:], ref.offsets[1:]
    ref_len = np.linalg.norm(ro, axis=1)
    bad = np.linalg.norm(off - ro, axis=1) > rel_tol * ref_len + abs_tol_cm
    if not bad.any():
        return None
    scale = float(np.linalg.norm(off, axis=1).sum() / ref_len.sum())
    j = int(np.flatnonzero(bad)[0]) + 1
    return (f"LaFAN1's joints, but its bones are {scale:.3g}x LaFAN1's length" if abs(scale - 1) > rel_tol else
            f"LaFAN1's joints, but bone {ref.names[j]!r} points another way than LaFAN1's (another up axis or bone axes)")


def lafan1_clip_mismatch(clip) -> str | None:
    """:func:`lafan1_mismatch` of the clip's skeleton, and also None only when the motion
    stands along +Y: a LaFAN1 clip written Z up (``upaxis``) goes through a rig map too."""
    why = lafan1_mismatch(clip.skeleton)
    if why is None:
        from .upaxis import clip_up_rotation
        if clip_up_rotation(clip, 0, clip.skeleton.index("Head")) is not None:
            why = "LaFAN1's skeleton, but the character stands along +Z (a Z-up clip)"
    return why


def lafan1_contact_joints() -> list[int]:
    """Indices of [LeftFoot, LeftToe, RightFoot, RightToe], the 4 contact joints."""
    d = _lafan1_json()
    names = d["joints"]
    c = d["foot_contact_joints"]
    return [names.index(n) for n in c["left"] + c["right"]]


LAFAN1_FPS = 30
