# Parameters of the Chordata simulator node (ros2 run chordata_sim sim --ros-args --params-file ...).
# SimConfig.from_yaml() reads the physical sections (arm, pneumatics, tracker, integrator, rod) from
# this file too; its values are the defaults of SimConfig().  Units and meanings: README.md.
/**:
  ros__parameters:
    plant: pcc                   # pcc (chordata_sim's PCC model) or rod (a Cosserat rod, PyElastica)
    seed: 0                      # seeds every noise source (tracker noise, dropouts, pressure sensors)
    real_time_factor: 1.0        # > 1: run faster than real time and publish /clock
    publish_markers: false       # visualization_msgs/MarkerArray of the backbone
    frame_id: chordata_base
    tip_topic: chordata/tip
    command_topic: chordata/pressure_cmd
    state_topic: chordata/pressure_state
    marker_topic: chordata/backbone
    diagnostics_period_s: 1.0
    arm:
      segment_lengths_m: [0.16, 0.15, 0.14]   # m
      bellows_radius_m: [0.04, 0.033, 0.026]   # m
      bellows_area_m2: [0.0007, 0.00049, 0.00031]   # m^2
      bellows_phase_deg: [0.0, 0.0, 0.0]   # deg
      segment_mass_kg: [0.3, 0.22, 0.15]   # kg
      platform_mass_kg: [0.08, 0.06, 0.05]   # kg
      bending_stiffness_nm_per_rad: [4.0, 2.4, 1.3]   # N m/rad
      stiffening_per_rad2: 1.5   # 1/rad^2
      pressure_stiffening: 0.2   # 
      damping_ratio: 0.15   # 
      gravity_mps2: 9.81   # m/s^2
      mount_tilt_deg: 0.0   # deg
      payload_kg: 0.0   # kg
      tip_offset_m: 0.0   # m
    pneumatics:
      pressure_min_kpa: 0.0   # kPa
      pressure_max_kpa: 40.0   # kPa
      tau_fill_s: 0.12   # s
      tau_vent_s: 0.16   # s
      dead_time_s: 0.02   # s
      hysteresis_widths_kpa: [0.0, 0.5, 1.0, 1.5]   # kPa
      hysteresis_weights: [0.55, 0.15, 0.15, 0.15]   # 
      sensor_noise_kpa: 0.05   # kPa
    tracker:
      rate_hz: 20.0   # Hz
      noise_std_m: 0.00025   # m
      latency_s: 0.05   # s
      dropout_rate: 0.01   # 
      dropout_mean_frames: 1.5   # frames
      bias_m: [0.0, 0.0, 0.0]   # m
    integrator:
      substep_s: 0.025   # s
    rod:                 # plant 'rod' only (the Cosserat rod); the PCC plant ignores it
      elements_per_segment: [11, 10, 9]
      time_step_s: 0.00025   # s
      axial_stiffness_n: 2000.0   # N
      shear_stiffness_n: 2000.0   # N
      torsion_ratio: 0.667   # GJ / EI
      damping_anchor_hz: [1.98, 6.4]   # Hz
