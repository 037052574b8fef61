# The control PC's half of a two-computer graph (docs/usage.md "Two computers"): the encoder service, the
# controller and the reference; record:=true adds the recorder.  The robot PC runs
# chordata_driver robot.launch.yaml (or the simulator).
#   ros2 launch dkmpc_controller control.launch.yaml model:=models/dkmpc.npz record:=true bag:=bags/run1
launch:
- arg:
    name: model
    description: the model file (.npz) for the encoder and the mpc
- arg:
    name: trajectory
    default: O
    description: the reference (O, T, H, U, circle, figure8, targets, steps, or a CSV path)
- arg:
    name: namespace
    default: ''
    description: ROS namespace pushed onto every node (e.g. arm2)
- arg:
    name: record
    default: 'false'
    description: true also records the tip, the commands and the pressure states into bag
- arg:
    name: bag
    default: bags/run
    description: the recorder's output folder (must not exist yet)
- group:
  - push-ros-namespace:
      namespace: $(var namespace)
  - node:
      pkg: dkmpc_model
      exec: encoder
      name: encoder
      output: screen
      param:
      - from: $(find-pkg-share dkmpc_model)/config/encoder.yaml
      - name: model
        value: $(var model)
  - node:
      pkg: dkmpc_controller
      exec: mpc
      name: mpc
      output: screen
      param:
      - from: $(find-pkg-share dkmpc_controller)/config/mpc.yaml
      - name: model
        value: $(var model)
  - node:
      if: $(var record)
      pkg: dkmpc_model
      exec: record
      name: dkmpc_record
      output: screen
      args: -o $(var bag)
  - node:
      pkg: dkmpc_controller
      exec: reference
      name: reference
      output: screen
      param:
      - from: $(find-pkg-share dkmpc_controller)/config/reference.yaml
      - name: trajectory
        value: $(var trajectory)
