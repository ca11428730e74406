"""Rig maps: carry clips from engine and mocap rigs onto LaFAN1 and back."""
from .names import auto_match, choose_preset, load_preset, preset_names
from .rigmap import RigMap, check_output
from .carryback import onto_rig
from .structure import StructureError, match_structure

__all__ = ["RigMap", "check_output", "onto_rig", "match_structure", "StructureError", "preset_names", "load_preset", "choose_preset", "auto_match"]
