# The end-to-end test in CI: a few small scenes, a tiny network, few training steps. The oracle must
# still reach >= 95% (the geometry is right even when the network is weak).
generate:
  part: bracket
  camera: {width: 256, height: 208, fx: 433.2, fy: 433.2}
  view_plan: {views: 3}
  parts: {count: [5, 6]}
  render: {samples: 2}
  stereo: {samples: 4}
train:
  num_threads: 2
  progress: false
  net: {width: 0.25, full_res_channels: 0, det_width: 0.125}
  data: {det_width: 256, det_height: 224}
  keypoints: {epochs: 2, batch_size: 16, warmup_steps: 5}
  detector: {epochs: 2, batch_size: 8, warmup_steps: 5}
validate:
  views_curve: [1, 2, 3]
  report_scenes: 1
recipe:
  train_scenes: 3
  test_scenes: 2
  # one fine-tune on a grown training set, so the recipe of the benchmark's network runs in CI
  fine_tunes: [{train_scenes: 4, keypoint_epochs: 1, detector_epochs: 1}]
