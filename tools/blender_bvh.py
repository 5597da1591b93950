"""Import BVH files with Blender's own importer and dump the world positions of every bone head.

Run inside Blender (3.x):
    blender -b --factory-startup --python tools/blender_bvh.py -- OUT.json IN.bvh [IN.bvh ...]

OUT.json is a list with one entry per input: {"file", "names" (bones in the file's order), "heads"
(frames x bones x 3)}, in the BVH's own axes (Y up: Blender's Z-up import with axis_up='Y',
axis_forward='-Z' is undone). Plain JSON, since Blender's Python may have no NumPy. Blender 3.4's
importer opens files with mode 'rU', which Python 3.11 refuses: open() is wrapped to drop the 'U'.
"""

import builtins
import json
import sys

import bpy

_open = builtins.open


def _open_without_u(file, mode="r", *args, **kwargs):
    return _open(file, mode.replace("U", ""), *args, **kwargs)


builtins.open = _open_without_u


def heads(path: str) -> tuple[list, list[str]]:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_anim.bvh(
        filepath=path,
        global_scale=1.0,
        frame_start=1,
        use_fps_scale=False,
        update_scene_fps=False,
        update_scene_duration=True,
        rotate_mode="NATIVE",
        axis_forward="-Z",
        axis_up="Y",
    )
    armature = next(obj for obj in bpy.context.scene.objects if obj.type == "ARMATURE")
    action = armature.animation_data.action
    first, last = (int(round(v)) for v in action.frame_range)
    names = [bone.name for bone in armature.data.bones]
    scene = bpy.context.scene
    out = []
    for frame in range(first, last + 1):
        scene.frame_set(frame)
        world = armature.matrix_world
        # Blender (x, y, z) = BVH (x, -z, y): back to the file's Y-up axes.
        points = [world @ armature.pose.bones[name].head for name in names]
        out.append([[p.x, p.z, -p.y] for p in points])
    return out, names


def main() -> None:
    args = sys.argv[sys.argv.index("--") + 1 :]
    target, sources = args[0], args[1:]
    results = []
    for source in sources:
        positions, names = heads(source)
        results.append({"file": source, "names": names, "heads": positions})
    with _open(target, "w") as handle:
        json.dump(results, handle)


main()
