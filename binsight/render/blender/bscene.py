"""Scene objects in Blender from a job description: bin, ground, parts, materials, lights, world.

Lengths in the job are mm; Blender works in metres (one conversion, here).
"""

from __future__ import annotations

import math

import bpy
from mathutils import Matrix

MM = 0.001


def reset() -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    # Orphan data from a previous scene would grow memory over a long run.
    for coll in (bpy.data.meshes, bpy.data.materials, bpy.data.images, bpy.data.lights, bpy.data.cameras):
        for block in list(coll):
            coll.remove(block)


def _box(name: str, size_mm: tuple[float, float, float], centre_mm: tuple[float, float, float]) -> bpy.types.Object:
    mesh = bpy.data.meshes.new(name)
    sx, sy, sz = (s * MM / 2 for s in size_mm)
    verts = [(x, y, z) for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)]
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    mesh.from_pydata(verts, [], faces)
    mesh.update()
    ob = bpy.data.objects.new(name, mesh)
    ob.location = tuple(c * MM for c in centre_mm)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def principled(name: str, spec: dict) -> bpy.types.Material:
    """Principled BSDF; optional procedural wear: noise on roughness and a faint bump."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    bsdf = nt.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*spec["color"], 1.0)
    bsdf.inputs["Metallic"].default_value = spec["metallic"]
    bsdf.inputs["Roughness"].default_value = spec["roughness"]
    wear = spec.get("wear", 0.0)
    if wear > 0:
        coord = nt.nodes.new("ShaderNodeTexCoord")
        # Per-instance pattern: 3D noise at object coordinates shifted by the seed (4D noise with
        # the seed as W costs about twice as much, and the bump node evaluates it three times per
        # shading point). A few octaves: finer ones fall below a pixel at bin distance.
        shift = nt.nodes.new("ShaderNodeVectorMath")
        shift.operation = "ADD"
        seed = spec.get("wear_seed", 0.0)
        shift.inputs[1].default_value = (0.01 * seed, 0.017 * seed, 0.023 * seed)
        nt.links.new(coord.outputs["Object"], shift.inputs[0])
        noise = nt.nodes.new("ShaderNodeTexNoise")
        noise.noise_dimensions = "3D"
        noise.inputs["Scale"].default_value = spec.get("wear_scale", 400.0)
        noise.inputs["Detail"].default_value = spec.get("wear_detail", 3.0)
        nt.links.new(shift.outputs["Vector"], noise.inputs["Vector"])
        rng = nt.nodes.new("ShaderNodeMapRange")
        rng.inputs["To Min"].default_value = max(0.0, spec["roughness"] - wear)
        rng.inputs["To Max"].default_value = min(1.0, spec["roughness"] + wear)
        nt.links.new(noise.outputs["Fac"], rng.inputs["Value"])
        nt.links.new(rng.outputs["Result"], bsdf.inputs["Roughness"])
        bump = nt.nodes.new("ShaderNodeBump")
        bump.inputs["Strength"].default_value = spec.get("bump", 0.05)
        bump.inputs["Distance"].default_value = 0.0002
        nt.links.new(noise.outputs["Fac"], bump.inputs["Height"])
        nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    return mat


def build_bin(spec: dict) -> list[bpy.types.Object]:
    """Floor and four walls as separate boxes: exact BOX collision shapes, no mesh margins."""
    ix, iy, iz = spec["inner_mm"]
    w, f = spec["wall_mm"], spec["floor_mm"]
    parts = [
        ("bin_floor", (ix + 2 * w, iy + 2 * w, f), (0, 0, -f / 2)),
        ("bin_wall_xn", (w, iy + 2 * w, iz), (-(ix + w) / 2, 0, iz / 2)),
        ("bin_wall_xp", (w, iy + 2 * w, iz), ((ix + w) / 2, 0, iz / 2)),
        ("bin_wall_yn", (ix, w, iz), (0, -(iy + w) / 2, iz / 2)),
        ("bin_wall_yp", (ix, w, iz), (0, (iy + w) / 2, iz / 2)),
    ]
    mat = principled("bin", spec["material"])
    obs = []
    for name, size, centre in parts:
        ob = _box(name, size, centre)
        ob.data.materials.append(mat)
        obs.append(ob)
    return obs


def build_ground(spec: dict, below_mm: float) -> bpy.types.Object:
    ob = _box("ground", (3000.0, 3000.0, 10.0), (0, 0, -below_mm - 5.0))
    ob.data.materials.append(principled("ground", spec["material"]))
    return ob


def import_ply(path: str, name: str) -> bpy.types.Object:
    bpy.ops.wm.ply_import(filepath=path, global_scale=MM, forward_axis="Y", up_axis="Z")
    ob = bpy.context.selected_objects[0]
    ob.name = name
    # Bake the importer's scale into the mesh so the object scale is 1 (physics rescales objects).
    sx, sy, sz = ob.scale
    if (sx, sy, sz) != (1.0, 1.0, 1.0):
        ob.data.transform(Matrix.Diagonal((sx, sy, sz, 1.0)))
        ob.scale = (1.0, 1.0, 1.0)
    for poly in ob.data.polygons:
        poly.use_smooth = False
    return ob


def place(ob: bpy.types.Object, location_mm, quat_wxyz) -> None:
    ob.rotation_mode = "QUATERNION"
    ob.rotation_quaternion = quat_wxyz
    ob.location = tuple(c * MM for c in location_mm)


def build_lights(specs: list[dict]) -> None:
    for i, s in enumerate(specs):
        light = bpy.data.lights.new(f"light{i}", type=s["type"])
        light.energy = s["power_w"]
        light.color = s["color"]
        if s["type"] == "AREA":
            light.size = s.get("size_mm", 200.0) * MM
        if s["type"] == "SPOT":
            light.spot_size = math.radians(s.get("spot_deg", 60.0))
        ob = bpy.data.objects.new(f"light{i}", light)
        ob.location = tuple(c * MM for c in s["location_mm"])
        # Aim at the bin centre: lights look down their -Z.
        direction = -ob.location.copy()
        ob.rotation_mode = "QUATERNION"
        ob.rotation_quaternion = direction.to_track_quat("-Z", "Y")
        bpy.context.scene.collection.objects.link(ob)


def build_world(spec: dict) -> None:
    world = bpy.data.worlds.new("world")
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (*spec["color"], 1.0)
    bg.inputs["Strength"].default_value = spec["strength"]
    bpy.context.scene.world = world
