"""BVH motion capture files: parser, FK, joint-name presets, retargeting onto keytween's skeleton, export.

BVH semantics, as Blender's importer and most tools read them: a joint's local transform is a
translation followed by its rotation channels multiplied in the order the file lists them, so
`CHANNELS 3 Zrotation Xrotation Yrotation` means R = Rz @ Rx @ Ry (intrinsic rotations, degrees).
The translation is the joint's OFFSET, except that position channels, where a joint has them,
replace the matching OFFSET components (this is how a root's Xposition... channels place it).
End Sites are kept as channel-less joints named "<parent>/End Site".

Reading a file into a keytween Motion takes the world positions of the BVH joints that a preset
(or a JSON mapping) names for each of our 22 SMPL joints, then re-poses keytween's own skeleton
with those bone directions (see retarget_joints). Files written by save_bvh load back without a preset.

The package: `parse` (reading, the file's own FK), `presets` (joint names), `retarget` (a file as a
Motion), `export` (writing).
"""

from keytween.bvh.export import UNIT_METRES, Units, format_bvh, save_bvh
from keytween.bvh.parse import Bvh, BvhJoint, bvh_local_transforms, bvh_world_positions, parse_bvh, read_bvh
from keytween.bvh.presets import CMU_UNIT, PRESET_NAMES, PRESETS, Preset, detect_preset, load_mapping
from keytween.bvh.retarget import BvhOptions, bvh_to_motion, load_bvh, retarget_joints

__all__ = [
    "CMU_UNIT",
    "PRESETS",
    "PRESET_NAMES",
    "UNIT_METRES",
    "Bvh",
    "BvhJoint",
    "BvhOptions",
    "Preset",
    "Units",
    "bvh_local_transforms",
    "bvh_to_motion",
    "bvh_world_positions",
    "detect_preset",
    "format_bvh",
    "load_bvh",
    "load_mapping",
    "parse_bvh",
    "read_bvh",
    "retarget_joints",
    "save_bvh",
]
