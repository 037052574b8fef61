# Parameters of `ros2 run chordata_driver tracker` (see the package README for every parameter).
# Hardware-specific values have no defaults: give them here or on the command line, e.g.
#   ros2 run chordata_driver tracker --ros-args --params-file config/tracker.yaml \
#     -p backend:=mtc -p mtc.library:=/usr/lib/libMTC.so \
#     -p mtc.calibration_dir:=/etc/Claronav/MicronTracker4/CalibrationFiles \
#     -p mtc.marker_dir:=/etc/Claronav/MicronTracker4/Markers -p mtc.marker_name:=tip \
#     -p "calibration.translation_m:=[0.0, 0.0, 0.8]" -p "calibration.rotation_xyzw:=[1.0, 0.0, 0.0, 0.0]"
tracker:
  ros__parameters:
    # backend: mtc | udp                        (required)
    # calibration.translation_m: [x, y, z]      (required: camera origin in chordata_base, m)
    # calibration.rotation_xyzw: [x, y, z, w]   (required: camera orientation in chordata_base)
    #   (ros2 run chordata_driver calibrate writes both into a params file)
    autostart: true                 # configure + activate at start; false: lifecycle services
    tip_topic: chordata/tip
    pose_topic: chordata/tip_pose
    publish_pose: false
    frame_id: chordata_base
    tip_offset_m: [0.0, 0.0, 0.0]
    clock:
      mode: auto                    # mtc: arrival (the device clock drifts), udp: device
      latency_s: 0.0
      warn_moved_ms: 20.0
    plausible:                      # metres in chordata_base: tips outside are not published
      min_m: [-0.6, -0.6, -0.3]
      max_m: [0.6, 0.6, 0.8]
    read_timeout_s: 0.5
    stale_after_s: 1.0
    diagnostics_period_s: 1.0
    mtc:
      # library, calibration_dir, marker_dir, marker_name: required for backend mtc
      streaming_mode: []            # keep the camera's mode (it is read back and reported)
      handle_bits: 64
      template_index_base: auto
      rotation: conjugate
    udp:
      host: 127.0.0.1
      port: 5005
      allowed_sources: [127.0.0.1]
