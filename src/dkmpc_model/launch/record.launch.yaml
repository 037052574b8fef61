# A training recording (docs/usage.md "Recording a training bag"): the recorder, then the random excitation;
# when excite ends (duration_s) the launch stops the recorder, which closes the bag.  Start the
# simulator or the robot's drivers (chordata_driver robot.launch.yaml) first.
#   ros2 launch dkmpc_model record.launch.yaml bag:=bags/run1 duration_s:=600.0 seed:=1
launch:
- arg:
    name: bag
    description: the output bag folder (must not exist yet), e.g. bags/run1
- arg:
    name: duration_s
    default: '600.0'
    description: seconds of excitation (then 0 kPa, and the recording ends)
- arg:
    name: seed
    default: '0'
    description: seed of the random pressure schedule
- arg:
    name: storage
    default: mcap
    description: the bag's storage format (mcap or sqlite3)
- arg:
    name: namespace
    default: ''
    description: ROS namespace pushed onto both nodes (e.g. arm2)
- group:
  - push-ros-namespace:
      namespace: $(var namespace)
  - node:
      pkg: dkmpc_model
      exec: record
      name: dkmpc_record
      output: screen
      args: -o $(var bag) -s $(var storage)
  - node:
      pkg: dkmpc_model
      exec: excite
      name: excite
      output: screen
      on_exit: shutdown
      param:
      - from: $(find-pkg-share dkmpc_model)/config/excite.yaml
      - name: duration_s
        value: $(var duration_s)
      - name: seed
        value: $(var seed)
