name: oval
description: >
  An elliptical loop of black tape (semi-axes 1.3 m x 0.85 m, about 6.8 m a lap) on a light
  wooden floor. The default world.
floor:
  size: [3.6, 2.6]
  texture: wood
  color: [200, 170, 130]
line:
  closed: true
  width: 0.02
  color: [22, 22, 22]
  waypoints: [[1.300, 0.000], [1.236, 0.263], [1.052, 0.500], [0.764, 0.688], [0.402, 0.808], [0.000, 0.850], [-0.402, 0.808], [-0.764, 0.688], [-1.052, 0.500], [-1.236, 0.263], [-1.300, 0.000], [-1.236, -0.263], [-1.052, -0.500], [-0.764, -0.688], [-0.402, -0.808], [-0.000, -0.850], [0.402, -0.808], [0.764, -0.688], [1.052, -0.500], [1.236, -0.263]]
