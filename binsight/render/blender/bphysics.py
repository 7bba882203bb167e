"""Dropping parts into the bin with Blender's rigid-body world (Bullet), stepped frame by frame
until every part has settled or the time limit is reached.

At real scale Bullet lets MESH collision shapes fall through, so the physics world can be scaled
(`world_scale`, lengths and gravity): the probe measured x10 to settle MESH shapes with no overlap.
"""

from __future__ import annotations

import time

import bpy

MM = 0.001


def _add_rigid(ob: bpy.types.Object, kind: str, shape: str, spec: dict) -> None:
    with bpy.context.temp_override(object=ob, active_object=ob, selected_objects=[ob]):
        bpy.ops.rigidbody.object_add(type=kind)
    rb = ob.rigid_body
    rb.collision_shape = shape
    if shape == "MESH":
        rb.mesh_source = "BASE"
    rb.friction = spec["friction"]
    rb.restitution = spec["restitution"]
    rb.use_margin = True
    rb.collision_margin = spec["margin_mm"] * MM * spec["world_scale"]
    if kind == "ACTIVE":
        rb.mass = 0.1
        rb.linear_damping = 0.1
        rb.angular_damping = 0.2


def simulate(parts: list[bpy.types.Object], statics: list[bpy.types.Object], spec: dict) -> dict:
    """Returns {"settled", "settle_time_s", "frames", "wall_s", "poses": [(location_m, quat_wxyz)]}."""
    scene = bpy.context.scene
    s = float(spec["world_scale"])
    t0 = time.time()
    for ob in [*parts, *statics]:
        ob.location = ob.location * s
        ob.scale = (s, s, s)
    bpy.context.view_layer.update()
    with bpy.context.temp_override(scene=scene):
        bpy.ops.rigidbody.world_add()
    world = scene.rigidbody_world
    world.substeps_per_frame = spec["substeps"]
    world.solver_iterations = spec["solver_iterations"]
    scene.gravity = (0.0, 0.0, -9.81 * s)
    fps = spec["fps"]
    scene.render.fps = fps
    max_frames = int(spec["max_seconds"] * fps)
    world.point_cache.frame_start = 1
    world.point_cache.frame_end = max_frames + 1
    for ob in statics:
        _add_rigid(ob, "PASSIVE", "BOX", spec)
    for ob in parts:
        _add_rigid(ob, "ACTIVE", spec["shape"], spec)
    threshold = spec["speed_threshold_mm_s"] * MM * s / fps  # per-frame displacement
    calm_needed = max(1, int(spec["calm_seconds"] * fps))
    calm = 0
    prev = [ob.matrix_world.translation.copy() for ob in parts]
    frame = 1
    settled = False
    for frame in range(1, max_frames + 1):
        scene.frame_set(frame)
        cur = [ob.matrix_world.translation.copy() for ob in parts]
        moving = max(((c - p).length for c, p in zip(cur, prev, strict=True)), default=0.0)
        prev = cur
        calm = calm + 1 if moving < threshold and frame > 5 else 0
        if calm >= calm_needed:
            settled = True
            break
    poses = []
    for ob in parts:
        m = ob.matrix_world.copy()
        loc, rot, _ = m.decompose()
        poses.append(((loc / s)[:], rot[:]))
    # Freeze the result: without rigid bodies the render frames cannot re-simulate.
    for ob in [*parts, *statics]:
        with bpy.context.temp_override(object=ob, active_object=ob, selected_objects=[ob]):
            bpy.ops.rigidbody.object_remove()
    with bpy.context.temp_override(scene=scene):
        bpy.ops.rigidbody.world_remove()
    for ob, (loc, rot) in zip(parts, poses, strict=True):
        ob.scale = (1.0, 1.0, 1.0)
        ob.rotation_mode = "QUATERNION"
        ob.location = loc
        ob.rotation_quaternion = rot
    for ob in statics:
        ob.scale = (1.0, 1.0, 1.0)
        ob.location = ob.location / s
    scene.frame_set(1)
    bpy.context.view_layer.update()
    return {
        "settled": settled,
        "settle_time_s": frame / fps,
        "frames": frame,
        "wall_s": time.time() - t0,
        "poses": [(list(loc), list(rot)) for loc, rot in poses],
    }
