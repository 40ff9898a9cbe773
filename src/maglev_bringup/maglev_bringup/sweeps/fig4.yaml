# Fig. 4 of the paper (Sec. 4.1): RMS of the delayed error e_hat_k over the 2 -> 5 -> 2 mm transition for
# every alpha = beta in {2, ..., 8} and omega_c in {540, 640, ..., 1440} rad/s (70 points), law (14) with
# k_p = 5000 1/s^2, k_d = 195 1/s, gamma_v = 1, at the paper's 32 kHz (M = 1). The same grid as fig6.yaml:
# both draw Figs. 4 and 6, so a table made by one serves the other (same --out: nothing is run again).
name: fig4
description: "Fig. 4: RMS of e_hat over alpha = beta in 2..8 and omega_c in 540..1440 rad/s, law (14)"
figures: [fig4, fig6]
law: mfc_v
scenario: vertical        # lift-off to 2 mm in 2 s, hold, 2 -> 5 -> 2 mm (0.5 s transitions, 0.2 s hold)
block: 1                  # M = 1: the paper's 32 kHz control
stabilised: {at: 2.5, window: 0.25, max_error_um: 100.0}   # abort if not stabilised after the lift-off
set:
  controller.predict_horizon: 0.0   # the paper's laws (25), as they were designed (maglev.yaml predicts)
  controller.kp: 5000.0
  controller.kd: 195.0
  # the law's own k_p, k_d off: it runs with the shared ones above
  controller.kp_mfc_v: 0.0
  controller.kd_mfc_v: 0.0
  controller.gamma_v: 1.0
  estimator.N: 0
  estimator.T: 0.0        # the window from omega_c
grid:
  estimator.alpha: {from: 2, to: 8, step: 1}
  estimator.wc: {from: 540, to: 1440, step: 100}
same:
  estimator.beta: estimator.alpha
