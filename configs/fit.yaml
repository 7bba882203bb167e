# `binsight fit PART --out DIR`: any part's whole job at the default generator preset (640x512, fx 1083,
# 8 views, active stereo), the same config for every part: bin, part count and camera distance follow
# the part's size (generate.sizing), and training runs by step budgets, so a pile of 60 small nuts costs
# what 16 brackets do. Sized for 2 h on a 2-core CPU: the budget it prints first is measured on the machine.
train:
  progress: true
  keypoints: {steps: 6000, batch_size: 16, lr: 3.0e-3, warmup_steps: 100}
  detector: {steps: 1000, batch_size: 8, lr: 3.0e-3, warmup_steps: 50}
  data: {det_width: 320, det_height: 256}
validate:
  views_curve: [1, 2, 4, 8]
recipe:
  train_scenes: 24
  test_scenes: 3
  test_objects: 40  # a large part fits a bin only a few times: more test scenes, so its line counts 40 parts
