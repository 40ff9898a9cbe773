name: switching
description: >-
  One run through every law, live: lift off with the MBC, hover at 2 mm and hand over to MFC-v, -F, -u and -i
  and back to the MBC between two control steps, then a 0.4 A additive current fault on magnet 1 that is
  cleared 0.5 s later. gamma_i0 = 25 m/(A s^2): the paper's 40 is unstable at the default 1 kHz control rate;
  25 is the choice of `maglev sweep graph_gamma_i0` (sweeps/graph_gamma_i0.yaml).
initial_mm: [5.5, 5.5, 5.5]
reference:
  all: [[0.0, 2.0, 2.0]]
switches:
  - {t: 2.5, law: mfc_v}
  - {t: 3.0, law: mfc_F}
  - {t: 3.5, law: mfc_u}
  - {t: 4.0, law: mfc_i}
  - {t: 4.5, law: mbc}
faults:
  - {kind: current_additive, channel: 1, value: 0.4, t: 5.0, t_end: 5.5}
parameters:
  controller: {gamma_i0: 25.0}
duration: 6.0
evaluation: [2.5, 6.0]
