name: sensor_step
description: Abrupt sensor fault of 0.2 mm on y_1 while hovering at 2 mm (Sec. 4.4.2, Fig. 15).
initial_mm: [5.5, 5.5, 5.5]
reference:
  all: [[0.0, 2.0, 2.0]]
faults:
  - {kind: sensor_step, channel: 1, value: 0.0002, t: 3.0}
duration: 3.6
evaluation: [3.0, 3.6]
