"""Formats and skeletons: quaternions, Skeleton, Clip, FK, BVH, UsdSkel, glTF, rig maps.

Never imports torch.
"""
from . import quat
from .clip import Clip
from .errors import InputError, ModelError, RigMapError, UsdInbetweenError
from .kinematics import clip_fk, fk, ik
from .skeleton import Skeleton, lafan1

__all__ = ["quat", "Clip", "Skeleton", "lafan1", "fk", "ik", "clip_fk",
           "InputError", "RigMapError", "ModelError", "UsdInbetweenError"]
