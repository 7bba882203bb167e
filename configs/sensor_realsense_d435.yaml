# RealSense-D435-like active stereo: 55 mm baseline, 1280x720 depth imager scaled by 1/2
# (87 x 58 degrees field of view: fx = 640 / tan(43.5 deg) / 2).
generate:
  camera: {width: 640, height: 360, fx: 337.0, fy: 337.0, depth_scale: 0.1}
  view_plan: {distance_mm: [500, 700]}
  stereo:
    enabled: true
    baseline_mm: 55.0
    depth_range_mm: [300, 1000]
    projector: {pattern_scale: 1.5}
