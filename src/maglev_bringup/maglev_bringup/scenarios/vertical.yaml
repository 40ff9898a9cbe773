name: vertical
description: Vertical motion 2 -> 5 -> 2 mm, 0.5 s transitions, 0.2 s holds (Sec. 4.1, 4.3.1, Fig. 11).
initial_mm: [5.5, 5.5, 5.5]
reference:
  all: [[0.0, 2.0, 2.0], [2.5, 0.5, 5.0], [3.2, 0.5, 2.0]]
duration: 3.9
evaluation: [2.5, 3.9]
