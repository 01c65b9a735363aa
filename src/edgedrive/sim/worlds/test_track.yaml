name: test_track
description: >
  A larger closed track (about 12.9 m a lap) whose curvature varies from straight to a 0.37 m
  radius, on light grey carpet, with distractors: a second tape line that crosses it, tape patches
  and a stain.
floor:
  size: [6.2, 3.4]
  texture: carpet
  color: [188, 186, 182]
line:
  closed: true
  width: 0.022
  color: [24, 24, 26]
  waypoints: [[2.782, 0.000], [2.649, 0.287], [2.321, 0.518], [1.861, 0.659], [1.397, 0.719], [1.037, 0.758], [0.796, 0.846], [0.595, 1.004], [0.340, 1.184], [0.000, 1.305], [-0.378, 1.316], [-0.729, 1.230], [-1.040, 1.105], [-1.351, 0.988], [-1.704, 0.877], [-2.076, 0.735], [-2.381, 0.532], [-2.541, 0.275], [-2.543, 0.000], [-2.444, -0.264], [-2.306, -0.515], [-2.135, -0.756], [-1.881, -0.969], [-1.507, -1.102], [-1.049, -1.115], [-0.604, -1.019], [-0.256, -0.891], [-0.000, -0.827], [0.252, -0.877], [0.596, -1.005], [1.053, -1.119], [1.555, -1.137], [2.005, -1.033], [2.350, -0.833], [2.592, -0.579], [2.744, -0.297]]
distractors:
  - {type: crossing_line, waypoints: [[-0.3, -1.6], [0.1, 1.6]], width: 0.02, color: [30, 30, 32]}
  - {type: patch, center: [1.6, -0.4], size: [0.15, 0.05], yaw_deg: 25, color: [60, 60, 64]}
  - {type: patch, center: [-1.5, 0.2], size: [0.08, 0.08], yaw_deg: 0, color: [30, 30, 30]}
  - {type: stain, center: [0.6, 0.9], radius: 0.25, color: [110, 108, 112], softness: 0.7}
  - {type: stain, center: [-2.0, -0.6], radius: 0.18, color: [175, 172, 168], softness: 0.5}
