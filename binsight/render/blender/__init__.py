"""Scripts run inside Blender's Python (bpy): the only code of binsight that imports bpy."""
