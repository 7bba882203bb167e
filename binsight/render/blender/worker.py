"""Renders one scene job in this process: `python -m binsight.render.blender.worker JOB.json`.

Reads the job (written by binsight/render/generate.py), drops the parts, removes those that left the
bin, renders every view's passes into the job's folder and writes result.json there last, so a
result.json means the folder is complete. Run one job per process: memory stays flat.
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time


def _inside_bin(loc_mm, bin_spec: dict) -> bool:
    ix, iy, iz = bin_spec["inner_mm"]
    x, y, z = loc_mm
    return abs(x) <= ix / 2 and abs(y) <= iy / 2 and -1.0 <= z <= iz + 40.0


def render_ir(out, v, cam, cam_ob, projector, job, stereo) -> dict[str, str]:
    """The IR images under the projector (other lights off, weak ambient), same materials as RGB: the
    right one, and the left one too unless it came from the RGB render (brender.setup_shared_ir_left)."""
    import bpy

    from binsight.render.blender import bprojector, brender

    scene = bpy.context.scene
    lights = [ob for ob in scene.objects if ob.type == "LIGHT" and ob is not projector]
    bg = scene.world.node_tree.nodes["Background"]
    saved = (scene.cycles.samples, scene.cycles.use_denoising, bg.inputs["Strength"].default_value)
    for ob in lights:
        ob.hide_render = True
    projector.hide_render = False
    bg.inputs["Strength"].default_value = stereo["ambient"]
    scene.cycles.samples = stereo["samples"]
    scene.cycles.use_denoising = stereo["denoise"]
    scene.render.use_compositing = False  # the plain combined image; the passes belong to the RGB view
    sides = [("right", bprojector.right_t_w2c(cam["t_w2c"], stereo["baseline_mm"]))]
    if not stereo["shared_left"]:
        sides.insert(0, ("left", cam["t_w2c"]))
    paths = {}
    for side, t_w2c in sides:
        brender.set_camera(cam_ob, job["K"], job["width"], job["height"], cam["R_w2c"], t_w2c)
        path = os.path.join(out, f"ir_{side}_{v:03d}.png")
        scene.render.filepath = path
        bpy.ops.render.render(write_still=True)
        paths[f"ir_{side}"] = path
    scene.render.use_compositing = True
    for ob in lights:
        ob.hide_render = False
    projector.hide_render = not stereo["shared_left"]
    scene.cycles.samples, scene.cycles.use_denoising, bg.inputs["Strength"].default_value = saved
    return paths


def run(job_path: str) -> None:
    import bpy

    from binsight.render.blender import bphysics, bprojector, brender, bscene

    with open(job_path) as f:
        job = json.load(f)
    out = job["out_dir"]
    timings: dict[str, float] = {}
    cpu: dict[str, float] = {}
    t = time.time()
    c = time.process_time()
    bscene.reset()
    statics = bscene.build_bin(job["bin"])
    bscene.build_ground(job["ground"], job["bin"]["floor_mm"])
    parts = []
    for p in job["parts"]:
        ob = bscene.import_ply(job["models"][str(p["obj_id"])], f"part{p['inst']}")
        bscene.place(ob, p["location_mm"], p["quat_wxyz"])
        ob.data.materials.clear()
        ob.data.materials.append(bscene.principled(f"mat{p['inst']}", p["material"]))
        parts.append(ob)
    timings["build"] = time.time() - t
    cpu["build"] = time.process_time() - c
    t, c = time.time(), time.process_time()
    sim = bphysics.simulate(parts, statics, job["physics"])
    timings["physics"] = time.time() - t
    cpu["physics"] = time.process_time() - c
    kept = []
    for p, ob, (loc_m, quat) in zip(job["parts"], parts, sim["poses"], strict=True):
        loc_mm = [c * 1000.0 for c in loc_m]
        inside = _inside_bin(loc_mm, job["bin"])
        kept.append({"inst": p["inst"], "obj_id": p["obj_id"], "target": p["target"], "location_mm": loc_mm,
                     "quat_wxyz": list(quat), "kept": inside})
        if inside:
            ob.pass_index = p["inst"] + 1
        else:
            bpy.data.objects.remove(ob, do_unlink=True)
    bscene.build_lights(job["lights"])
    bscene.build_world(job["world"])
    brender.setup_render(job["render"], job["width"], job["height"])
    cam_data = bpy.data.cameras.new("cam")
    cam_ob = bpy.data.objects.new("cam", cam_data)
    bpy.context.scene.collection.objects.link(cam_ob)
    bpy.context.scene.camera = cam_ob
    stereo = job.get("stereo")
    projector = None
    if stereo:
        K = job["K"]
        fov_tan = 1.15 * max(job["width"] / 2 / K[0], job["height"] / 2 / K[4])
        projector = bprojector.build_projector(stereo["projector"], fov_tan)
        if stereo["shared_left"]:
            brender.setup_shared_ir_left(projector, stereo["ambient"], job["world"]["strength"],
                                         job["render"]["denoise"], stereo["denoise"])
    views = []
    timings["render"] = timings["ir"] = 0.0
    cpu["render"] = cpu["ir"] = 0.0
    for v, cam in enumerate(job["cameras"]):
        t, c = time.time(), time.process_time()
        brender.set_camera(cam_ob, job["K"], job["width"], job["height"], cam["R_w2c"], cam["t_w2c"])
        if projector is not None:
            # The projector sits on the rig between the IR cameras and lights both IR images.
            bprojector.place_like_camera(projector, cam["R_w2c"], cam["t_w2c"], stereo["projector_offset_mm"])
        views.append(brender.render_view(out, v))
        timings["render"] += time.time() - t
        cpu["render"] += time.process_time() - c  # all of Cycles' threads
        if stereo:
            t, c = time.time(), time.process_time()
            views[-1].update(render_ir(out, v, cam, cam_ob, projector, job, stereo))
            timings["ir"] += time.time() - t
            cpu["ir"] += time.process_time() - c
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    result = {"physics": {k: sim[k] for k in ("settled", "settle_time_s", "frames", "wall_s")},
              "parts": kept, "views": views, "timings": timings, "cpu": cpu, "peak_rss_mb": peak_mb}
    tmp = os.path.join(out, "result.json.tmp")
    with open(tmp, "w") as f:
        json.dump(result, f, indent=1)
    os.replace(tmp, os.path.join(out, "result.json"))


if __name__ == "__main__":
    run(sys.argv[1])
