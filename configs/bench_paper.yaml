# bench/bench_paper.py: the paper-like benchmark at the default generator preset (640x512, fx 1083,
# 8 views, 12-20 parts, active stereo); ~70 min to the first network on 2 cores, ~4 h with the fine-tunes.
generate:
  part: bracket
  # The bracket's scenes as they were before sizing followed the part (the kept network's test scenes):
  # auto gives 299x199x100 mm, 12-20 parts, 602-803 mm for it.
  bin: {inner_mm: [300, 200, 100]}
  view_plan: {distance_mm: [600, 800]}
  parts: {count: [12, 20]}
  stereo: {keep_ir: true}   # so bench/bench_stereo.py can re-match the test scenes with other settings
train:
  progress: true
  # 40 epochs (7360 steps on 28 scenes): ours 91.2% against 86.0% at 16 epochs (docs/method.md).
  keypoints: {epochs: 40, batch_size: 16, lr: 3.0e-3, warmup_steps: 100}
  detector: {epochs: 40, batch_size: 8, lr: 3.0e-3, warmup_steps: 50}
  data: {det_width: 320, det_height: 256}
validate:
  views_curve: [1, 2, 4, 8]
recipe:
  train_scenes: 28
  test_scenes: 4
  # The 28-scene network fine-tuned on 56, 84, then 112 scenes; `--set 'recipe.fine_tunes=[]'` stops at 28.
  fine_tunes:
    - {train_scenes: 56, keypoint_epochs: 12, detector_epochs: 6}
    - {train_scenes: 84, keypoint_epochs: 6, detector_epochs: 3}
    - {train_scenes: 112, keypoint_epochs: 5, detector_epochs: 3}
