# `make demo` / `binsight demo`: the embedded zigzag bracket end to end on a 2-core CPU in under
# 20 minutes. Images are half the sensor's size so the renders fit the budget; expect a partly trained
# network (see README), a strong oracle, and the full report. The keypoint net needs ~600 steps before
# its votes leave the object's centre (the part is nearly 180-degree symmetric from above), so the
# budget goes to training steps (~11 min where bf16 autocast runs, ~28 min on an fp32-only AVX2 CPU).
generate:
  part: bracket
  # The bracket's scenes as they were before sizing followed the part (the kept network's test scenes):
  # auto gives 299x199x100 mm, 12-20 parts, 602-803 mm for it.
  bin: {inner_mm: [300, 200, 100]}
  camera: {width: 320, height: 256, fx: 541.5, fy: 541.5}
  view_plan: {views: 4, distance_mm: [600, 800]}
  parts: {count: [8, 12]}
  render: {samples: 4}
  stereo: {samples: 4}
train:
  progress: true
  net: {width: 0.5, full_res_channels: 0, det_width: 0.25}
  data: {det_width: 320, det_height: 256}
  keypoints: {epochs: 7, batch_size: 16, lr: 3.0e-3, warmup_steps: 100}
  detector: {epochs: 16, batch_size: 8, lr: 3.0e-3, warmup_steps: 50}
validate:
  views_curve: [1, 2, 4]
recipe:
  train_scenes: 40
  test_scenes: 4
