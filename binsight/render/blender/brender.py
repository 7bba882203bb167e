"""Cameras and render passes: RGB (Cycles), planar depth (Z pass) and object index, one view at a time,
and with active stereo the left IR image from the same render (light groups).

Camera convention: the job gives OpenCV world-to-camera poses (x right, y down, z forward).
Blender cameras look down -Z with +Y up, so camera-to-world in Blender is R_c2w_cv @ diag(1, -1, -1).
"""

from __future__ import annotations

import glob
import os

import bpy
from mathutils import Matrix, Vector

MM = 0.001


def setup_render(spec: dict, width: int, height: int) -> None:
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"  # before touching passes: IndexOB exists only under Cycles
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = spec["samples"]
    cy.use_adaptive_sampling = False
    cy.max_bounces = spec["max_bounces"]
    cy.diffuse_bounces = spec["diffuse_bounces"]
    cy.caustics_reflective = cy.caustics_refractive = spec["caustics"]
    cy.use_denoising = spec["denoise"]
    if spec["denoise"]:
        cy.denoiser = "OPENIMAGEDENOISE"
        cy.denoising_prefilter = "FAST"
        cy.denoising_quality = "FAST"
    cy.seed = spec["seed"]
    # With at most a handful of lights the light tree only costs: 12% of the CPU per view, and the
    # images were the same (mean |diff| 0.5 of 255 levels, same high-frequency noise).
    cy.use_light_tree = False
    scene.render.threads_mode = "FIXED"
    scene.render.threads = spec["threads"]
    scene.render.resolution_x = width
    scene.render.resolution_y = height
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.view_settings.view_transform = "Standard"
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.color_depth = "8"
    # Raw renders are read once by the generator and deleted: compressing them only costs CPU.
    scene.render.image_settings.compression = 0
    vl = scene.view_layers[0]
    vl.use_pass_z = True
    vl.use_pass_object_index = True
    scene.use_nodes = True
    nt = scene.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    rl = nt.nodes.new("CompositorNodeRLayers")
    rl.name = "Render Layers"
    comp = nt.nodes.new("CompositorNodeComposite")
    comp.name = "Composite"
    nt.links.new(rl.outputs["Image"], comp.inputs["Image"])
    out = nt.nodes.new("CompositorNodeOutputFile")
    out.name = "passes"
    out.format.file_format = "OPEN_EXR"
    out.format.color_depth = "32"
    out.format.color_mode = "RGB"
    out.format.exr_codec = "ZIP"
    out.file_slots.clear()
    out.file_slots.new("z_")
    out.file_slots.new("index_")
    nt.links.new(rl.outputs["Depth"], out.inputs["z_"])
    nt.links.new(rl.outputs["IndexOB"], out.inputs["index_"])


def _mix(nt, op: str, a, b=None, color=None):
    node = nt.nodes.new("CompositorNodeMixRGB")
    node.blend_type = op
    node.inputs["Fac"].default_value = 1.0
    nt.links.new(a, node.inputs[1])
    if b is not None:
        nt.links.new(b, node.inputs[2])
    else:
        node.inputs[2].default_value = (*color, 1.0)
    return node.outputs["Image"]


def _denoised(nt, image, rl):
    node = nt.nodes.new("CompositorNodeDenoise")
    node.prefilter = "FAST"
    node.quality = "FAST"
    nt.links.new(image, node.inputs["Image"])
    nt.links.new(rl.outputs["Denoising Normal"], node.inputs["Normal"])
    nt.links.new(rl.outputs["Denoising Albedo"], node.inputs["Albedo"])
    return node.outputs["Image"]


def setup_shared_ir_left(projector: bpy.types.Object, ambient: float, world_strength: float,
                         denoise_rgb: bool, denoise_ir: bool) -> None:
    """One render per view gives both the RGB image and the left IR image: the left IR camera is the
    RGB camera, so only the light differs, and light transport is linear in the lights. Light groups
    split the render by source (RGB lights, world, projector); RGB = lights + world, IR left =
    projector + world x (ambient / world strength), i.e. the IR pass's weak ambient. A sum that is to
    be denoised is denoised here (Cycles' own denoiser sees only the combined image). Saves one of
    three renders per view."""
    scene = bpy.context.scene
    vl = scene.view_layers[0]
    for name in ("rgb", "world", "ir"):
        vl.lightgroups.add(name=name)
    for ob in scene.objects:
        if ob.type == "LIGHT":
            ob.lightgroup = "ir" if ob is projector else "rgb"
    scene.world.lightgroup = "world"
    projector.hide_render = False
    vl.cycles.denoising_store_passes = denoise_rgb or denoise_ir
    scene.cycles.use_denoising = False
    nt = scene.node_tree
    rl = nt.nodes["Render Layers"]
    comp = nt.nodes["Composite"]
    rgb = _mix(nt, "ADD", rl.outputs["Combined_rgb"], rl.outputs["Combined_world"])
    k = ambient / world_strength
    ir = _mix(nt, "ADD", rl.outputs["Combined_ir"], _mix(nt, "MULTIPLY", rl.outputs["Combined_world"], color=(k, k, k)))
    if denoise_rgb:
        rgb = _denoised(nt, rgb, rl)
    if denoise_ir:
        ir = _denoised(nt, ir, rl)
    nt.links.new(rgb, comp.inputs["Image"])
    out = nt.nodes.new("CompositorNodeOutputFile")
    out.name = "ir_left"
    out.format.file_format = "PNG"
    out.format.color_mode = "RGB"
    out.format.color_depth = "8"
    out.format.compression = 0
    out.file_slots.clear()
    out.file_slots.new("ir_left_")
    nt.links.new(ir, out.inputs["ir_left_"])


def set_camera(cam_ob: bpy.types.Object, K: list[float], width: int, height: int, R_w2c, t_w2c) -> None:
    fx, fy, cx, cy = K[0], K[4], K[2], K[5]
    cam = cam_ob.data
    cam.sensor_fit = "HORIZONTAL"
    cam.sensor_width = 36.0
    cam.lens = fx * cam.sensor_width / width
    scene = bpy.context.scene
    scene.render.pixel_aspect_x = 1.0
    scene.render.pixel_aspect_y = fx / fy if fy > 0 else 1.0
    # OpenCV samples pixel j at u = j; Blender at j + 0.5 from the image edge.
    cam.shift_x = (cx - (width - 1) / 2.0) / width
    cam.shift_y = ((height - 1) / 2.0 - cy) / width
    cam.clip_start = 0.05
    cam.clip_end = 10.0
    R = Matrix([R_w2c[0:3], R_w2c[3:6], R_w2c[6:9]])
    t = Vector(t_w2c) * MM
    R_c2w = R.transposed()
    centre = -(R_c2w @ t)
    flip = Matrix(((1, 0, 0), (0, -1, 0), (0, 0, -1)))
    M = (R_c2w @ flip).to_4x4()
    M.translation = centre
    cam_ob.matrix_world = M


def render_view(out_dir: str, view: int) -> dict[str, str]:
    scene = bpy.context.scene
    nodes = scene.node_tree.nodes
    vdir = os.path.join(out_dir, f"passes_{view:03d}")
    nodes["passes"].base_path = vdir
    ir_left = nodes.get("ir_left")
    if ir_left is not None:
        ir_left.base_path = vdir
    rgb = os.path.join(out_dir, f"rgb_{view:03d}.png")
    scene.render.filepath = rgb
    bpy.ops.render.render(write_still=True)
    found = {"rgb": rgb if os.path.exists(rgb) else None}
    for key, pattern in (("z", "z_*.exr"), ("index", "index_*.exr")) + (
            (("ir_left", "ir_left_*.png"),) if ir_left is not None else ()):
        hits = sorted(glob.glob(os.path.join(vdir, pattern)))
        found[key] = hits[-1] if hits else None
    if not all(found.values()):
        raise RuntimeError(f"render of view {view} wrote no {[k for k, v in found.items() if not v]} in {vdir}")
    return found
