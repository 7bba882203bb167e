# binsight defaults, written out. Every key is validated by binsight/config/schema.py; --set overrides any.
cad:
  units: auto                 # auto | mm | m | inch; auto refuses ambiguous extents
  plausible_size_mm: [10, 600]  # largest side of a part that `auto` accepts
  max_faces: 2000000
  n_keypoints: 10             # FPS keypoints; the centre is added as the last one
  surface_samples: 20000
  symmetry: auto              # auto | none | path to a BOP-style symmetry JSON
  symmetry_tolerance: 0.01    # relative to the diameter
  max_symmetry_order: 64
  seed: 0
