# The simulated graph in one command (docs/usage.md "Running the nodes by hand"): the simulator, the encoder
# service, the reference and the controller; viz:=true adds the Foxglove live view.
#   ros2 launch dkmpc_controller sim.launch.yaml model:=runs/cache/seed0-n45607/dkmpc-h2i2.npz
# ROS 2's YAML launch format: the same file runs with ros2 launch on a full Jazzy install.
launch:
- arg:
    name: model
    description: the model file (.npz) for the encoder and the mpc, e.g. runs/cache/seed0-n45607/dkmpc-h2i2.npz from ./dkmpc demo
- arg:
    name: trajectory
    default: O
    description: the reference (O, T, H, U, circle, figure8, targets, steps, or a CSV path)
- arg:
    name: namespace
    default: ''
    description: ROS namespace pushed onto every node (e.g. arm2)
- arg:
    name: real_time_factor
    default: '1.0'
    description: simulated seconds per wall second; above 1 the sim publishes /clock and the others run on it
- arg:
    name: viz
    default: 'false'
    description: true also starts the Foxglove live view (ws://127.0.0.1:8765)
- let:
    name: use_sim_time
    value: $(eval '$(var real_time_factor) > 1.0')
- group:
  - push-ros-namespace:
      namespace: $(var namespace)
  - node:
      pkg: chordata_sim
      exec: sim
      name: chordata_sim
      output: screen
      param:
      - from: $(find-pkg-share chordata_sim)/config/sim.yaml
      - name: real_time_factor
        value: $(var real_time_factor)
  - node:
      pkg: dkmpc_model
      exec: encoder
      name: encoder
      output: screen
      param:
      - from: $(find-pkg-share dkmpc_model)/config/encoder.yaml
      - name: model
        value: $(var model)
      - name: use_sim_time
        value: $(var use_sim_time)
  - node:
      pkg: dkmpc_controller
      exec: mpc
      name: mpc
      output: screen
      param:
      - from: $(find-pkg-share dkmpc_controller)/config/mpc.yaml
      - name: model
        value: $(var model)
      - name: use_sim_time
        value: $(var use_sim_time)
  - node:
      pkg: dkmpc_controller
      exec: reference
      name: reference
      output: screen
      param:
      - from: $(find-pkg-share dkmpc_controller)/config/reference.yaml
      - name: trajectory
        value: $(var trajectory)
      - name: use_sim_time
        value: $(var use_sim_time)
  - node:
      if: $(var viz)
      pkg: dkmpc_controller
      exec: viz
      name: viz
      output: screen
      param:
      - name: use_sim_time
        value: $(var use_sim_time)
