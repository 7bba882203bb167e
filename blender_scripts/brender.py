"""Cameras and render passes: RGB (Cycles), planar depth (Z pass) and object index, one view at a time.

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
    vl = scene.view_layers[0]
    vl.use_pass_z = True
    vl.use_pass_object_index = True
    scene.use_nodes = True
    nt = scene.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    rl = nt.nodes.new("CompositorNodeRLayers")
    comp = nt.nodes.new("CompositorNodeComposite")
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
    passes = scene.node_tree.nodes["passes"]
    vdir = os.path.join(out_dir, f"passes_{view:03d}")
    passes.base_path = vdir
    rgb = os.path.join(out_dir, f"rgb_{view:03d}.png")
    scene.render.filepath = rgb
    bpy.ops.render.render(write_still=True)
    z = sorted(glob.glob(os.path.join(vdir, "z_*.exr")))
    ix = sorted(glob.glob(os.path.join(vdir, "index_*.exr")))
    if not (z and ix and os.path.exists(rgb)):
        raise RuntimeError(f"render of view {view} wrote no passes in {vdir}")
    return {"rgb": rgb, "z": z[-1], "index": ix[-1]}
