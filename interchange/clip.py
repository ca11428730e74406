"""The Clip type: one animation on one skeleton."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import quat
from .errors import InputError
from .skeleton import Skeleton


@dataclass
class Clip:
    """Local joint rotations ``(T, J, 4)`` (w, x, y, z), local joint translations
    ``(T, J, 3)`` (the root's is the root position; other joints usually repeat the
    skeleton offsets), frames per second and a boolean key mask ``(T,)``.
    """

    skeleton: Skeleton
    rotations: np.ndarray
    positions: np.ndarray
    fps: float = 30.0
    keys: np.ndarray | None = None
    name: str = ""
    source: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.rotations = np.asarray(self.rotations, dtype=np.float64)
        self.positions = np.asarray(self.positions, dtype=np.float64)
        J = self.skeleton.num_joints
        if self.rotations.ndim != 3 or self.rotations.shape[1:] != (J, 4):
            raise InputError(f"{self.source or 'clip'}: rotations have shape {self.rotations.shape}, expected (T, {J}, 4)")
        T = self.rotations.shape[0]
        if self.positions.shape != (T, J, 3):
            raise InputError(f"{self.source or 'clip'}: positions have shape {self.positions.shape}, expected ({T}, {J}, 3)")
        if self.keys is None:
            self.keys = np.ones(T, dtype=bool)
        self.keys = np.asarray(self.keys, dtype=bool)
        if self.keys.shape != (T,):
            raise InputError(f"{self.source or 'clip'}: key mask has shape {self.keys.shape}, expected ({T},)")
        if not (self.fps > 0 and np.isfinite(self.fps)):
            raise InputError(f"{self.source or 'clip'}: frame rate {self.fps} is not positive")

    @classmethod
    def from_root(cls, skeleton: Skeleton, rotations, root_positions, **kw) -> "Clip":
        """Build a clip whose non-root translations are the skeleton's offsets."""
        rotations = np.asarray(rotations, dtype=np.float64)
        T = rotations.shape[0]
        pos = np.repeat(skeleton.offsets[None], T, axis=0)
        pos[:, 0] = np.asarray(root_positions, dtype=np.float64).reshape(T, 3)
        return cls(skeleton, rotations, pos, **kw)

    @property
    def num_frames(self) -> int:
        return self.rotations.shape[0]

    def __len__(self) -> int:
        return self.num_frames

    @property
    def root_positions(self) -> np.ndarray:
        return self.positions[:, 0]

    def copy(self, **changes) -> "Clip":
        d = dict(skeleton=self.skeleton, rotations=self.rotations.copy(), positions=self.positions.copy(),
                 fps=self.fps, keys=self.keys.copy(), name=self.name, source=self.source, meta=dict(self.meta))
        d.update(changes)
        return Clip(**d)

    def slice(self, start: int, stop: int) -> "Clip":
        return self.copy(rotations=self.rotations[start:stop].copy(), positions=self.positions[start:stop].copy(),
                         keys=self.keys[start:stop].copy())

    def check_finite(self) -> None:
        """Raise InputError naming the first frame and joint with a non-finite value."""
        for arr, what in ((self.rotations, "rotation"), (self.positions, "translation")):
            bad = ~np.isfinite(arr).all(axis=-1)
            if bad.any():
                t, j = np.argwhere(bad)[0]
                raise InputError(f"{self.source or 'clip'}: non-finite {what} at frame {t}, joint {self.skeleton.names[j]!r}")

    def unrolled(self) -> "Clip":
        """A copy with hemisphere-continuous quaternions over time."""
        return self.copy(rotations=quat.unroll(quat.normalize(self.rotations), axis=0))


def clips_to_write(clip: Clip, variations=None) -> list[Clip]:
    """The clips a writer writes: ``variations`` (all on ``clip``'s skeleton) or ``clip``,
    each checked for non-finite values."""
    clips = list(variations) if variations else [clip]
    for k, c in enumerate(clips):
        if not isinstance(c, Clip):
            raise InputError(f"variation {k} is not a Clip")
        if not c.skeleton.same_topology(clip.skeleton):
            raise InputError(f"variation {k} ({c.name or c.source}) has a different skeleton from the clip")
        c.check_finite()
    return clips
