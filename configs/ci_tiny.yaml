# CI-sized generation: small images, few views, few parts, few samples.
generate:
  part: bracket
  scenes: 2
  camera: {width: 160, height: 128, fx: 270.75, fy: 270.75}
  view_plan: {views: 2}
  parts: {count: [4, 4]}
  physics: {max_seconds: 6}
  render: {samples: 2, threads: 2}
  # The generator's geometry tests compare depth/ with the ideal depth; tests/test_stereo.py covers
  # the stereo depth on its own small scenes.
  stereo: {enabled: false}
