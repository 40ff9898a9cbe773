# Fig. 8 of the paper (Sec. 4.1): the RMS of e_hat over the input gain of each MFC law, with
# k_p = 5000 1/s^2 and k_d = 195 1/s, alpha = beta = 4, omega_c = 840 rad/s. Each grid holds the paper's
# chosen value and the ones its text names: gamma_v 0.5 (unstable) and 0.6 (lowest RMS); gamma_F 0.84
# (from the model, unstable on the bed) and 1.0; gamma_u 1.4e-5 (better) and 1.6e-5 (from the model);
# gamma_i0 = 40 (chosen from the figure).
name: fig8
description: "Fig. 8: RMS over gamma_v, gamma_F, gamma_u and gamma_i0 (k_p = 5000, k_d = 195)"
figures: [fig8]
scenario: vertical
block: 1
stabilised: {at: 2.5, window: 0.25, max_error_um: 100.0}
set:
  controller.predict_horizon: 0.0   # the paper's laws (25), as they were designed (maglev.yaml predicts)
  controller.kp: 5000.0
  controller.kd: 195.0
  # the laws' own k_p, k_d off: each runs with the shared ones above
  controller.kp_mfc_v: 0.0
  controller.kd_mfc_v: 0.0
  controller.kp_mfc_F: 0.0
  controller.kd_mfc_F: 0.0
  controller.kp_mfc_u: 0.0
  controller.kd_mfc_u: 0.0
  controller.kp_mfc_i: 0.0
  controller.kd_mfc_i: 0.0
  estimator.alpha: 4.0
  estimator.beta: 4.0
  estimator.wc: 840.0
grids:
  - label: gamma_v
    law: mfc_v
    grid:
      controller.gamma_v: {from: 0.4, to: 1.6, step: 0.1}
  - label: gamma_F
    law: mfc_F
    grid:
      controller.gamma_F: [0.6, 0.7, 0.8, 0.84, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.6]
  - label: gamma_u
    law: mfc_u
    grid:
      controller.gamma_u: [1.0e-5, 1.2e-5, 1.3e-5, 1.4e-5, 1.5e-5, 1.6e-5, 1.7e-5, 1.8e-5, 2.0e-5, 2.4e-5]
  - label: gamma_i0
    law: mfc_i
    grid:
      controller.gamma_i0: {from: 10, to: 80, step: 5}
