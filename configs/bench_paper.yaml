# bench/bench_paper.py: the paper-like experiment (issue 7) at the default generator preset
# (640x512, fx = fy = 1083, 8 views, 12-20 parts, 8 spp, active stereo). The first network takes about
# 70 min on a 2-core CPU (session 5: data 22.7 min, training 45.5, validation 0.9), the fine-tunes
# below (demo.fine_tunes) about 4 h more; the paper used 500 training scenes and a GPU. An
# interrupted run resumes where it stopped; a run with another config is refused rather than mixed.
generate:
  part: bracket
  stereo: {keep_ir: true}   # so bench/bench_stereo.py can re-match the test scenes with other settings
train:
  progress: true
  # 40 epochs: 7360 steps on 28 scenes, ~40 min here; on session 2's 24 scenes 16 epochs gave ours
  # 86.0%, 40 gave 91.2%.
  keypoints: {epochs: 40, batch_size: 16, lr: 3.0e-3, warmup_steps: 100}
  detector: {epochs: 40, batch_size: 8, lr: 3.0e-3, warmup_steps: 50}
  data: {det_width: 320, det_height: 256}
validate:
  views_curve: [1, 2, 4, 8]
demo:
  train_scenes: 28
  test_scenes: 4
  # The reported network (README, "The paper-like benchmark"): the 28-scene network fine-tuned on 56,
  # then 84, then 112 training scenes (sessions 12-14 ran these steps by hand: 77 + 52 + 52 min of
  # training here, and ~30 min of generating per 28 scenes). `--set 'demo.fine_tunes=[]'` stops at
  # the 28-scene network (~70 min).
  fine_tunes:
    - {train_scenes: 56, keypoint_epochs: 12, detector_epochs: 6}
    - {train_scenes: 84, keypoint_epochs: 6, detector_epochs: 3}
    - {train_scenes: 112, keypoint_epochs: 5, detector_epochs: 3}
