"""The Blender driver: a scene job per subprocess, its outputs written as BOP files."""
