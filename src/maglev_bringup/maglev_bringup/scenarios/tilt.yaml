name: tilt
description: Tilting with three individual references and different transition times (Sec. 4.3.2, Fig. 12).
initial_mm: [5.5, 5.5, 5.5]
reference:
  y1: [[0.0, 2.0, 2.0], [2.5, 0.40, 2.4], [3.2, 0.5, 2.0]]
  y2: [[0.0, 2.0, 2.0], [2.5, 0.25, 1.6], [3.2, 0.5, 2.0]]
  y3: [[0.0, 2.0, 2.0], [2.5, 0.50, 2.3], [3.2, 0.5, 2.0]]
duration: 3.9
evaluation: [2.5, 3.9]
