name: lift_off
description: Lift-off from the screws (about 5.5 mm) to 2 mm in 2 s (Sec. 4.1).
initial_mm: [5.5, 5.5, 5.5]
reference:
  all: [[0.0, 2.0, 2.0]]      # [t_start s, duration s, target mm]
duration: 2.5
evaluation: [2.0, 2.5]
