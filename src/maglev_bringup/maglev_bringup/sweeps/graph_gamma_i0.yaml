# Gains for the graph's control rate. The graph runs at block_size M = 32 (1 kHz control, maglev.yaml);
# there four laws are stable with the paper's gains, but the current law (21) with the paper's
# gamma_i0 = 40 m/(A s^2) is not (README: "The block size M is the control period"). This sweep chooses
# gamma_i0 for M = 32 with the procedure of Sec. 4.1 (law (21), k_p = 5000 1/s^2, k_d = 195 1/s,
# alpha = beta = 4, omega_c = 840 rad/s): the stable value with the lowest RMS of e_hat. maglev.yaml and
# the switching scenario cite it. Reproduce: maglev sweep graph_gamma_i0 (about a minute on 2 cores).
name: graph_gamma_i0
description: "gamma_i0 of law (21) at the graph's M = 32 (1 kHz), by the Sec. 4.1 procedure"
figures: [fig8]
law: mfc_i
scenario: vertical
block: 32
stabilised: {at: 2.5, window: 0.25, max_error_um: 100.0}
set:
  controller.predict_horizon: 0.0   # the paper's laws (25), as they were designed (maglev.yaml predicts)
  controller.kp: 5000.0
  controller.kd: 195.0
  # the law's own k_p, k_d off: it runs with the shared ones above
  controller.kp_mfc_i: 0.0
  controller.kd_mfc_i: 0.0
  estimator.alpha: 4.0
  estimator.beta: 4.0
  estimator.wc: 840.0
grid:
  controller.gamma_i0: {from: 10, to: 50, step: 5}
