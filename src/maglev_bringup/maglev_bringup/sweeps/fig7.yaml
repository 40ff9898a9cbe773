# Fig. 7 of the paper (Sec. 4.1): law (14) with gamma_v = 1 over the k_p-k_d plane; per point the maximal
# current and the RMS of the three errors. The paper does not print its grid; this one covers its plot
# around the chosen k_p = 5000 1/s^2, k_d = 195 1/s (both on the grid) from gains too weak to hold the
# plate well to gains beyond the differentiator's delay (4 ms): k_p from 1000 to 10000 1/s^2 in steps of
# 1000 (natural frequency sqrt(k_p) = 32..100 rad/s) and k_d from 20 to 370 1/s in steps of 25 (damping
# k_d / (2 sqrt(k_p)) from 0.1 to 5.9), 150 points. alpha = beta = 4, omega_c = 840 rad/s (Sec. 4.1).
name: fig7
description: "Fig. 7: the k_p-k_d plane of law (14), gamma_v = 1, around (5000, 195)"
figures: [fig7]
law: mfc_v
scenario: vertical
block: 1
stabilised: {at: 2.5, window: 0.25, max_error_um: 100.0}
set:
  controller.predict_horizon: 0.0   # the paper's laws (25), as they were designed (maglev.yaml predicts)
  # the law's own k_p, k_d off: it runs with the shared ones of the grid
  controller.kp_mfc_v: 0.0
  controller.kd_mfc_v: 0.0
  controller.gamma_v: 1.0
  estimator.alpha: 4.0
  estimator.beta: 4.0
  estimator.wc: 840.0
grid:
  controller.kp: {from: 1000, to: 10000, step: 1000}
  controller.kd: {from: 20, to: 370, step: 25}
