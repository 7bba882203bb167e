"""Scripts run inside Blender's Python (bpy). The only code of binsight that imports bpy."""
