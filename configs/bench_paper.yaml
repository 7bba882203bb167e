# bench/bench_paper.py: the paper-like experiment (issue 7) at the default generator preset
# (640x512, fx = fy = 1083, 8 views, 12-20 parts, 8 spp, active stereo). Runs in about 70 min on a
# 2-core CPU (session 5: data 22.7 min, training 45.5, validation 0.9); the paper used 500 training
# scenes and a GPU, so raise demo.train_scenes and the epochs when there is time, into a fresh --out
# (an interrupted run resumes; a run with another config is refused rather than mixed).
# Sessions 8 and 9 fine-tuned this preset's network on 56, then 84 training scenes with `binsight
# train --init` (three rounds, ~40 min each), session 12 this preset's 28-scene network on 56 (77 min),
# session 13 that one on 84 (52 min), session 14 that one on 112 (52 min): README, "The paper-like
# benchmark".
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
