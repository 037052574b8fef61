# Parameters of `ros2 run dkmpc_model excite` (and the excitation that `collect_sim` steps in-process).
# ros2 run dkmpc_model excite --ros-args --params-file install/dkmpc_model/share/dkmpc_model/config/excite.yaml
excite:
  ros__parameters:
    command_topic: chordata/pressure_cmd
    seed: 0                  # seed of the random schedule
    signal: random           # random (the paper's) | multiscale | multisine | mix (README: "Excitation")
    n_channels: 9            # Chordata: 3 segments x 3 bellows
    lower_kpa: [0.0]         # per channel, or one value for all [kPa]
    upper_kpa: [40.0]        # per channel, or one value for all [kPa]
    hold_min_s: 0.3          # each level is held for a uniform random time in [hold_min_s, hold_max_s]
    hold_max_s: 2.0
    mode: step               # step | ramp | smooth (half cosine over transition_s)
    transition_s: 0.3        # ramp / smooth transition time, <= hold_min_s [s]
    multiscale_min_s: 0.1    # multiscale: holds log-uniform in [multiscale_min_s, multiscale_max_s] [s]
    multiscale_max_s: 5.0
    multisine_f_min_hz: 0.05 # multisine: multisine_tones tones log-spaced in [f_min, f_max] [Hz]
    multisine_f_max_hz: 2.0
    multisine_tones: 8
    mix_period_s: 20.0       # mix: multiscale and multisine alternate every mix_period_s [s]
    independent: true        # every channel switches at its own random times
    rate_hz: 20.0            # command publish rate [Hz]
    duration_s: 60.0         # stop after this long (0: no limit) [s]
    count: 0                 # or after this many commands (0: no limit)
    final_kpa: [0.0]         # pressure left on the valves at the end [kPa]
    final_repeats: 5         # the final command is sent this many times
    wait_for_subscriber_s: 10.0   # wait for a subscriber before starting (0: start at once) [s]
