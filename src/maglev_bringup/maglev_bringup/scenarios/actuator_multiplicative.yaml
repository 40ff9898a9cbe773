name: actuator_multiplicative
description: Abrupt multiplicative actuator fault (1 + 0.4) i_1 while hovering at 2 mm (Sec. 4.4.1).
initial_mm: [5.5, 5.5, 5.5]
reference:
  all: [[0.0, 2.0, 2.0]]
faults:
  - {kind: current_multiplicative, channel: 1, value: 0.4, t: 3.0}
duration: 3.6
evaluation: [3.0, 3.6]
