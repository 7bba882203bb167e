"""Active stereo in Blender: a spot light that projects a fixed random dot pattern, and the IR pair
(left = the RGB camera, right = shifted by the baseline along the camera's +x).

The spot's node tree maps each emitted direction (Texture Coordinate > Normal, light-local, looking
down -Z) to pattern coordinates by dividing by -z, then reads a dot image with Closest interpolation.
"""

from __future__ import annotations

import math

import bpy
import numpy as np
from mathutils import Matrix, Vector

MM = 0.001


def dot_pattern(width: int, height: int, density: float, radius_px: float, seed: int) -> np.ndarray:
    """Float RGBA pixels (bottom row first, as Blender stores them) of white dots on black."""
    rng = np.random.default_rng(seed)
    n = int(density * width * height / max(np.pi * radius_px**2, 1.0))
    img = np.zeros((height, width), np.float32)
    xs = rng.uniform(0, width, n)
    ys = rng.uniform(0, height, n)
    r = math.ceil(radius_px)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            if dx * dx + dy * dy <= radius_px * radius_px:
                xi = np.clip((xs + dx).astype(int), 0, width - 1)
                yi = np.clip((ys + dy).astype(int), 0, height - 1)
                img[yi, xi] = 1.0
    rgba = np.stack([img, img, img, np.ones_like(img)], axis=-1)
    return rgba[::-1].reshape(-1)


def build_projector(spec: dict, fov_tan: float) -> bpy.types.Object:
    w, h = spec["pattern_px"]
    image = bpy.data.images.new("dot_pattern", w, h, alpha=False, float_buffer=True)
    image.pixels.foreach_set(dot_pattern(w, h, spec["density"], spec["dot_radius_px"], spec["seed"]))
    image.pack()
    light = bpy.data.lights.new("projector", type="SPOT")
    light.energy = spec["power_w"]
    light.shadow_soft_size = 0.0  # a point source: sharp dots and sharp shadows
    light.spot_size = 2 * math.atan(fov_tan * math.sqrt(2.0))  # the cone holds the square pattern
    light.spot_blend = 0.0
    light.use_nodes = True
    nt = light.node_tree
    emission = next(n for n in nt.nodes if n.type == "EMISSION")
    coord = nt.nodes.new("ShaderNodeTexCoord")
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    nt.links.new(coord.outputs["Normal"], sep.inputs["Vector"])
    neg_z = nt.nodes.new("ShaderNodeMath")
    neg_z.operation = "MULTIPLY"
    neg_z.inputs[1].default_value = -2.0 * fov_tan
    nt.links.new(sep.outputs["Z"], neg_z.inputs[0])
    uv = []
    for axis in ("X", "Y"):
        div = nt.nodes.new("ShaderNodeMath")
        div.operation = "DIVIDE"
        nt.links.new(sep.outputs[axis], div.inputs[0])
        nt.links.new(neg_z.outputs[0], div.inputs[1])
        add = nt.nodes.new("ShaderNodeMath")
        add.operation = "ADD"
        add.inputs[1].default_value = 0.5
        nt.links.new(div.outputs[0], add.inputs[0])
        uv.append(add)
    comb = nt.nodes.new("ShaderNodeCombineXYZ")
    nt.links.new(uv[0].outputs[0], comb.inputs["X"])
    nt.links.new(uv[1].outputs[0], comb.inputs["Y"])
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.interpolation = "Closest"
    tex.extension = "CLIP"
    nt.links.new(comb.outputs["Vector"], tex.inputs["Vector"])
    nt.links.new(tex.outputs["Color"], emission.inputs["Color"])
    ob = bpy.data.objects.new("projector", light)
    bpy.context.scene.collection.objects.link(ob)
    ob.hide_render = True
    return ob


def place_like_camera(ob: bpy.types.Object, R_w2c, t_w2c, offset_x_mm: float) -> None:
    """Puts `ob` at the OpenCV camera pose shifted by offset_x along the camera's x, looking the same way."""
    R = Matrix([R_w2c[0:3], R_w2c[3:6], R_w2c[6:9]])
    R_c2w = R.transposed()
    centre = -(R_c2w @ (Vector(t_w2c) * MM)) + R_c2w @ Vector((offset_x_mm * MM, 0.0, 0.0))
    M = (R_c2w @ Matrix(((1, 0, 0), (0, -1, 0), (0, 0, -1)))).to_4x4()
    M.translation = centre
    ob.matrix_world = M


def right_t_w2c(t_w2c, baseline_mm: float) -> list[float]:
    # Camera centre moved by +B along camera x: t_right = t_left - (B, 0, 0).
    return [t_w2c[0] - baseline_mm, t_w2c[1], t_w2c[2]]
