# Parameters of `ros2 run dkmpc_controller reference --ros-args --params-file config/reference.yaml`.
# Defaults inside the simulator's workspace (package README, "Workspace").
reference:
  ros__parameters:
    trajectory: O
    size: 0.0            # 0: 0.04 m for letters, 0.08 m for targets
    centre: [0.0]        # [0.0]: 0,0,0.4485 m for letters, 0,0,0.4446 m for targets
    plane: xy
    duration_s: 25.0
    speed: 0.0
    dwell: 8.0
    dt: 0.05
    start_delay_s: 2.0
    repeat: false
    frame_id: chordata_base
    topic: dkmpc/reference
    plausible:
      min_m: [-0.6, -0.6, -0.3]
      max_m: [0.6, 0.6, 0.8]
    model_info_topic: dkmpc/model_info
