# maglev default configuration.
# This is a ROS 2 parameters file: every node of the graph gets it through
# `--ros-args --params-file`, and `maglev sim` reads the very same file, so the
# in-process simulator and the graph run with identical settings (`maglev sim`
# runs at the paper's M = 1 unless --block; the graph at block_size below).
# Units: SI (m, A, N, s, rad/s, Hz) unless a name says otherwise.
/**:
  ros__parameters:
    fs: 32000.0            # sample rate f_s of the gap sensors, Hz (paper: 32 kHz)
    # M: samples per message; the control period is M / f_s (paper: M = 1). 32 is the
    # smallest M at which the lockstep graph in a container came near one simulated
    # second per wall second (0.65 here on 2026-12-18, 1.2-1.4 on an earlier VM; M = 16,
    # 8, 4: 0.28, 0.12, 0.06; bench/bench_graph.py --blocks 32,16,8,4): its steps cost
    # messages, not arithmetic, so a smaller M only slows it (docs/performance.md)
    block_size: 32

/maglev/plate_sim:
  ros__parameters:
    seed: 1                # seed of sensor noise
    substeps: 1            # integration sub-steps per sample period

/maglev/sensor:
  ros__parameters:
    notch_enabled: true
    notch_frequency: 942.0 # rad/s, dominant plate mode (Remark 9)
    notch_q: 2.0           # quality factor of the notch
    sensors: [1, 2, 3]     # the three sensors used (Remark 2)

/maglev/estimator:
  ros__parameters:
    alpha: 4.0
    beta: 4.0
    N: 0
    wc: 840.0              # differentiator cutoff, rad/s
    T: 0.0                 # differentiator window, s (0: from wc)
    method: midpoint
    observer_poles: [-820.0, -840.0, -860.0]
    observer_lowpass_wc: 840.0

/maglev/controller:
  ros__parameters:
    law: mbc               # mbc | mfc_v | mfc_F | mfc_u | mfc_i
    fallback: mbc
    max_age: 0.1           # s: older estimates are stale -> that step lands (real time)
    kp: 5000.0             # 1/s^2
    kd: 195.0              # 1/s
    gamma_v: 1.0
    gamma_F: 1.0           # 1/kg
    gamma_u: 1.6e-5        # m^3/(A^2 s^2)
    gamma_i0: 40.0         # m/(A s^2) at y = 1 mm (the paper's, for its M = 1). At the graph's block_size 32
                           # law (21) needs 25, chosen by Sec. 4.1's procedure: `maglev sweep graph_gamma_i0`
                           # (sweeps/graph_gamma_i0.yaml, docs/sweeps.md); the switching scenario sets it
    reference_delay: false # delay y_r by the differentiator delay (Fig. 11)

/maglev/allocator:
  ros__parameters:
    h_min: 0.0008
    h_max: 0.0055
    i_max: 8.0
    a: [0.0, 0.5, 0.5]     # F_d4 rule (18)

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
