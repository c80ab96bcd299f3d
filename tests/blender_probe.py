"""Run inside Blender: import a BVH with Blender's own importer at its default settings and dump
the world positions of the Head, hand and foot bones (or of the bones named, comma-separated)
per frame as JSON.

    blender -b --factory-startup --python tests/blender_probe.py -- motion.bvh out.json [Hips,Spine,...]
"""
import bpy, sys, json, builtins
# Debian's Blender 3.4 runs on Python 3.11, where its own BVH importer's open(path, "rU") fails:
# drop the obsolete "U" so Blender's importer itself (unchanged otherwise) can run.
_open = builtins.open
builtins.open = lambda f, mode="r", *a, **k: _open(f, mode.replace("U", ""), *a, **k)
argv = sys.argv[sys.argv.index("--") + 1:]
bvh, out = argv[0], argv[1]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_anim.bvh(filepath=bvh)
arm = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"][0]
names = argv[2].split(",") if len(argv) > 2 else ["Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"]
scene = bpy.context.scene
res = {"frame_start": scene.frame_start, "frame_end": scene.frame_end, "bones": [b.name for b in arm.pose.bones], "pos": []}
act = arm.animation_data.action
f0, f1 = int(act.frame_range[0]), int(act.frame_range[1])
for f in range(f0, f1 + 1):
    scene.frame_set(f)
    res["pos"].append({n: list(arm.matrix_world @ arm.pose.bones[n].head) for n in names})
json.dump(res, open(out, "w"))
