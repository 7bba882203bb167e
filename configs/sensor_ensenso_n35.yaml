# Ensenso-N35-like active stereo sensor (the paper's ROBI setting), cropped to 640x512.
generate:
  camera: {width: 640, height: 512, fx: 1083.0, fy: 1083.0, depth_scale: 0.1}
  view_plan: {distance_mm: [600, 800]}
  stereo:
    enabled: true
    baseline_mm: 101.0
    depth_range_mm: [450, 1100]
