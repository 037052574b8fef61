# Parameters of `ros2 run dkmpc_controller mpc --ros-args --params-file config/mpc.yaml -p model:=PATH`.
# The model path has no default: it is given on the command line.  Values chosen by measurement
# on the simulator for the default state (./dkmpc bench dynamics; the package README, "Tuning");
# for a model of the paper's state (the tip alone) add config/paper_state.yaml on top.
mpc:
  ros__parameters:
    control_rate_hz: 20.0
    horizon: 10
    cost: tip
    q: [100.0]
    q_scaling: latent
    r: [0.01]
    r_rate: [10.0]
    terminal_weight: 1.0
    solver: daqp
    eps_abs: 0.0001
    eps_rel: 0.0001
    max_iter: 4000
    time_limit_s: 0.02
    u_min_kpa: 0.0
    u_max_kpa: 40.0
    delay_steps: 0
    delay_source: fixed
    offset_free: integral           # kalman: README, "Offset-free MPC by an observer" (with delay_source: stamps)
    observer_disturbance: latent
    observer_tip_noise_m: 0.00025
    observer_output_rate_m: 0.0001
    observer_input_rate_kpa: 0.2
    observer_encoder_noise_scale: 1.0
    observer_latent_ratio: 0.3
    integral_gain: 0.03
    integral_limit_m: 0.02
    integral_window_m: 0.005
    disturbance_gain: 0.2
    reference_lead_s: 0.0
    pose_timeout_s: 0.5
    on_pose_timeout: hold
    hold_timeout_s: 2.0
    diagnostics_period_s: 1.0
