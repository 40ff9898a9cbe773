# The paper's own set: the parameters of Scherer, Othmane, Rudolph as they run
# its experiments (Sec. 4, Table 2): the gains of Sec. 4.1-4.2, a control step per
# sample (M = 1), no compensation of any delay. A ROS 2 parameters file with the
# very keys of maglev.yaml (tests/test_config_files.py keeps the two so):
#   maglev sim table3 --params <this file>      the in-process Table 3 at M = 1
#   maglev launch --params <this file>          the graph at M = 1 (slow: one message per sample)
# maglev.yaml says which of its values differ from these, and why. Values the
# paper does not give (the notch's Q, the observer's low-pass cutoff, the
# simulator's and the nodes' own settings) are maglev.yaml's.
# Units: SI (m, A, N, s, rad/s, Hz) unless a name says otherwise.
/**:
  ros__parameters:
    fs: 32000.0            # sample rate f_s, Hz (Sec. 4: 32 kHz)
    block_size: 1          # M = 1: the control law runs at every sample

/maglev/plate_sim:
  ros__parameters:
    seed: 1
    substeps: 1

/maglev/sensor:
  ros__parameters:
    notch_enabled: true
    notch_frequency: 942.0 # rad/s, the plate's dominant mode (Remark 9)
    notch_q: 2.0           # not in the paper
    sensors: [1, 2, 3]     # Remark 2

/maglev/estimator:
  ros__parameters:
    alpha: 4.0             # Sec. 4.1: alpha = beta = 4, N = 0, wc = 840 rad/s, mid-point rule (Table 1)
    beta: 4.0
    N: 0
    wc: 840.0
    T: 0.0
    method: midpoint
    observer_poles: [-820.0, -840.0, -860.0]  # 1/s, Sec. 4.2
    observer_lowpass_wc: 840.0                # rad/s, not in the paper

/maglev/controller:
  ros__parameters:
    law: mbc
    fallback: mbc
    max_age: 0.1
    kp: 5000.0             # 1/s^2, k_p = c_P (Sec. 4.1, 4.2)
    kd: 195.0              # 1/s, k_d = c_D
    gamma_v: 1.0           # Remark 4, Fig. 8
    gamma_F: 1.0           # 1/kg, Sec. 4.1
    gamma_u: 1.6e-5        # m^3/(A^2 s^2), lambda * gamma_F
    gamma_i0: 40.0         # m/(A s^2), Fig. 8
    # a law's own k_p (1/s^2) and k_d (1/s) of (25) (not in the paper, which gives every law the kp and kd
    # above); 0: the shared kp, kd
    kp_mbc: 0.0
    kd_mbc: 0.0
    kp_mfc_v: 0.0
    kd_mfc_v: 0.0
    kp_mfc_F: 0.0
    kd_mfc_F: 0.0
    kp_mfc_u: 0.0
    kd_mfc_u: 0.0
    kp_mfc_i: 0.0
    kd_mfc_i: 0.0
    reference_delay: false # (14) as written; Fig. 11 shows the delayed reference apart
    predict_horizon: 0.0   # s: the laws act on e, e' predicted this far ahead (0: (25) as written)
    predict_model: false   # no prediction at all (predict_horizon 0)
    per_sample: false      # one input held over the block (at M = 1 the same)

/maglev/allocator:
  ros__parameters:
    h_min: 0.0008          # m: air gaps 0.8-5.5 mm, currents 0-8 A (Sec. 4)
    h_max: 0.0055
    i_max: 8.0
    a: [0.0, 0.5, 0.5]     # F_d4 = (F_2 + F_3) / 2 (Sec. 4.1)
    w_mbc: [1.0, 1.0, 1.0, 1.0]    # allocation (11): V = B^+ P, every magnet alike
    w_mfc_v: [1.0, 1.0, 1.0, 1.0]

/maglev/launcher:
  ros__parameters:
    mode: lockstep
    container: false
    rt_priority: 0
    nodes:
      - maglev_plant_sim/plate_sim
      - maglev_control/sensor
      - maglev_control/estimator
      - maglev_control/controller
      - maglev_control/allocator
