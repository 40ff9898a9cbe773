# maglev default configuration.
# This is a ROS 2 parameters file: every node of the graph gets it through
# `--ros-args --params-file`, and `maglev sim` reads the very same file, so the
# in-process simulator and the graph run with identical settings (`maglev sim`
# runs at the paper's M = 1 unless --block; the graph at block_size below).
# Units: SI (m, A, N, s, rad/s, Hz) unless a name says otherwise.
#
# The paper's own set is maglev_paper.yaml beside this file (the same keys;
# tests/test_config_files.py keeps them so): `maglev sim table3 --params
# <that file>`. Every value here is the paper's (Sec. 4, Table 2) except:
#   block_size 32   paper: M = 1 (a control step per sample). The graph's steps
#                   cost messages, not arithmetic (docs/performance.md), so it
#                   runs a step per block of 32 samples: control at 1 kHz.
#   gamma_F 1.1     paper: 1.0. At M = 32 law (17) with 1.0 holds every cell but
#                   the multiplicative fault (limit cycle on y1); 1.1 is the stable value
#                   with the lowest RMS over Table 3 (1.1 / 1.2 / 1.3 tried).
#   gamma_i0 25     paper: 40 (for its M = 1, where this plate needs 30 or less:
#                   docs/results.md). At M = 32 with the prediction below, 18 loses
#                   the plate and 20-28 hold every cell (22 with the lowest RMS);
#                   25 also holds the vertical experiment at M = 1, which 22 loses
#                   (`maglev sim` runs at M = 1 unless --block).
#   predict_horizon 2 ms  paper: none (0). Each command is held over the next
#   predict_model true    block and acts on estimates 4 ms old: the laws act on e, e'
#                   predicted 2 ms ahead with each law's own ultra-local model and
#                   the command already sent. A time, not a number of periods: 2 ms
#                   holds every cell at M = 1, 8, 16 and 32 and all but three at 64
#                   (2 periods: 1, 1, 0, 0 and 11 unstable; docs/results.md). At
#                   M = 32 it is the best of 0.5-4.5 ms measured.
#   observer_lowpass_wc 3000  not a paper value (the paper gives none; 840 before,
#                   the differentiators' cutoff). Its low-passes delay the MBC's
#                   estimates by 2-3 ms at 840 rad/s; at M = 32 that loses the
#                   multiplicative fault (1500: lost, 3000 / 8000: held).
#   w_mbc [1, 1, 1, 0.5]  paper: B^+ P (11), every magnet alike. The MBC's v - v_0
#                   (its deviation from the hover's, whose weight B^+ P still shares)
#                   is allocated with magnet 4 at half weight (W B^T (B W B^T)^-1 P):
#                   its gain margin rises from 1.46 to 1.95, and a +40 % current on
#                   magnet 4 is held at M = 32 (lost with B^+ P), the other magnets'
#                   too, with Table 3's MBC cells within issue 22's bound; MFC-v keeps
#                   B^+ P (w_mfc_v), whose margins fall with any weighting tried.
#   kd_mfc_u 97.5, kd_mfc_F 113, kd_mfc_i 170  paper: one k_d = 195 for every law (kd
#                   below, which the MBC keeps). A smaller k_d raises the F_d4 laws' gain
#                   margin on magnet 4 (MFC-F: 1.23 -> 1.75, MFC-u to 2.1, MFC-i 1.59 ->
#                   1.74): a +40 % current is then held on every magnet, and MFC-F's and
#                   MFC-u's Table 3 cells stay within issue 22's bound (MFC-F: 113 is the
#                   smallest k_d with its additive fault's y1 within it, 43.4 against 43.1
#                   at 110; 120 loses magnet 4). MFC-i's additive fault and sensor step
#                   stay over the bound, as with 195.
#   kp_mfc_v 9000, kd_mfc_v 120, gamma_v 1.2  paper: 5000, 195, 1.0. A larger gamma_v and
#                   a smaller k_d raise MFC-v's upper gain margins (magnet 4: 1.46 -> 1.86);
#                   k_p barely moves them and buys back the disturbance rejection: +40 % is
#                   held on every magnet (lost on 2 and 4 with the paper's). gamma_u is the
#                   paper's (1.6e-5; 1.4e-5 / 1.9e-5 / 2.2e-5 tried at M = 32).
#   With these, the 25 cells of Table 3 are stable at M = 32 in-process (4 with
#   the paper's laws and gamma_i0 25, a horizon of 0.5 ms before); docs/results.md,
#   "Control that accounts for its delays", gives the tables of every option tried.
# Values the paper does not give are marked "(not in the paper)" with the reason.
/**:
  ros__parameters:
    fs: 32000.0            # sample rate f_s of the gap sensors, Hz (paper: 32 kHz)
    # M: samples per message; the control period is M / f_s (paper: M = 1). 32 is the
    # smallest M at which the lockstep graph in a container comes near one simulated
    # second per wall second: its steps cost messages, not arithmetic, so a smaller M
    # only slows it (docs/performance.md; bench/bench_graph.py --blocks 32,16,8,4)
    block_size: 32

/maglev/plate_sim:
  ros__parameters:
    seed: 1                # seed of sensor noise (not in the paper: the simulated plate's)
    substeps: 1            # integration sub-steps per sample period (not in the paper: the simulator's)

/maglev/sensor:
  ros__parameters:
    notch_enabled: true
    notch_frequency: 942.0 # rad/s, dominant plate mode (Remark 9)
    notch_q: 2.0           # quality factor of the notch (not in the paper, which gives none; what other Q
                           # do under the multiplicative fault: docs/results.md)
    sensors: [1, 2, 3]     # the three sensors used (Remark 2)

/maglev/estimator:
  ros__parameters:
    alpha: 4.0             # alpha = beta = 4, N = 0, wc = 840 rad/s, mid-point rule: Sec. 4.1, Table 1
    beta: 4.0
    N: 0
    wc: 840.0              # differentiator cutoff, rad/s
    T: 0.0                 # differentiator window, s (0: from wc)
    method: midpoint
    observer_poles: [-820.0, -840.0, -860.0]  # 1/s, Sec. 4.2
    observer_lowpass_wc: 3000.0  # rad/s (not in the paper, which adds low-pass filters to the observer's
                                 # estimates to match the differentiator's stop-band, Fig. 10a, and gives no
                                 # cutoff). 840 (the differentiators' wc) delays the MBC 2-3 ms: at M = 32 it
                                 # loses the multiplicative fault; 3000 holds it (head comment)

/maglev/controller:
  ros__parameters:
    law: mbc               # mbc | mfc_v | mfc_F | mfc_u | mfc_i
    fallback: mbc          # the law that takes over when the active law's output is not finite (not in the paper)
    max_age: 0.1           # s: older estimates are stale -> that step lands (real time; not in the paper)
    kp: 5000.0             # 1/s^2 (k_p = c_P, Sec. 4.1, 4.2)
    kd: 195.0              # 1/s
    gamma_v: 1.2           # paper: 1.0; with kp_mfc_v, kd_mfc_v: margins on every magnet (head comment)
    gamma_F: 1.1           # 1/kg; paper: 1.0 (its model gives 0.84, unstable on its test bed). At M = 32 the
                           # multiplicative fault needs more: 1.1 (head comment)
    gamma_u: 1.6e-5        # m^3/(A^2 s^2)
    gamma_i0: 25.0         # m/(A s^2) at y = 1 mm; paper: 40 at its M = 1. At the graph's block_size 32 with the
                           # prediction below 20-28 hold every cell; 25 holds at M = 1 as well (head comment)
    # a law's own k_p (1/s^2) and k_d (1/s) of (25) (not in the paper, which gives every law the kp and kd
    # above); 0: the shared kp, kd
    kp_mbc: 0.0
    kd_mbc: 0.0
    kp_mfc_v: 9000.0   # 1/s^2; paper: kp (head comment)
    kd_mfc_v: 120.0    # 1/s; paper: kd
    kp_mfc_F: 0.0
    kd_mfc_F: 113.0    # 1/s; paper: kd (head comment)
    kp_mfc_u: 0.0
    kd_mfc_u: 97.5     # 1/s; paper: kd (head comment)
    kp_mfc_i: 0.0
    kd_mfc_i: 170.0    # 1/s; paper: kd (head comment)
    reference_delay: false # delay y_r by the differentiator delay (the remedy of Fig. 11; off: (14) as written)
    predict_horizon: 0.002 # s: the laws act on e, e' predicted this far ahead, at every block_size (paper: 0, (25)
                           # as written; not in the paper)
    predict_model: true    # the prediction's y'' is each law's own model f_hat + b u with the command already sent,
                           # not the differentiators' delayed y''_hat (not in the paper)
    per_sample: false      # true: one input per sample of the coming block (option 2b; not in the paper). Off: at
                           # M = 32 it holds every cell with 3 % more RMS (docs/results.md)

/maglev/allocator:
  ros__parameters:
    h_min: 0.0008          # m: the air gaps are limited to 0.8-5.5 mm, the currents to 0-8 A (Sec. 4)
    h_max: 0.0055
    i_max: 8.0
    a: [0.0, 0.5, 0.5]     # F_d4 rule (18): F_d4 = (F_2 + F_3) / 2 (Sec. 4.1)
    # allocation (11) of the MBC's v with a weight per magnet, W B^T (B W B^T)^-1 P on v's deviation from the
    # hover (paper: all 1, B^+ P): magnet 4 takes half a share of every correction, which raises its gain
    # margin from 1.46 to 1.95 and holds a +40 % current on any magnet at M = 32 (docs/results.md)
    w_mbc: [1.0, 1.0, 1.0, 0.5]
    w_mfc_v: [1.0, 1.0, 1.0, 1.0]  # MFC-v: B^+ P (its margins fall with any other weighting)

/maglev/launcher:
  ros__parameters:
    mode: lockstep         # lockstep | realtime
    # false: a process per node (ros2 run); true: every node in one process, one
    # executor (maglev_bringup.graph.container; lockstep steps ~3x faster)
    container: false
    # real time: 1-99 runs every node process's threads under SCHED_FIFO at this
    # priority once the nodes are up (needs CAP_SYS_NICE or `ulimit -r`); 0: the
    # normal scheduler (maglev_msgs_py.scheduling, docs/graph.md)
    rt_priority: 0
    # the graph `maglev launch` and maglev.launch.py start: "package/executable"
    # (as `ros2 run` names them), in start order
    nodes:
      - maglev_plant_sim/plate_sim
      - maglev_control/sensor
      - maglev_control/estimator
      - maglev_control/controller
      - maglev_control/allocator
