# The real robot's drivers (docs/usage.md "Switching from the simulator to the real robot"): the MicronTracker
# node and the valve driver, each with its config file.  The hardware arguments have no defaults.
#   ros2 launch chordata_driver robot.launch.yaml serial_port:=/dev/ttyACM0 mtc_library:=/usr/lib/libMTC.so \
#     calibration_dir:=/path/CalibrationFiles marker_dir:=/path/Markers marker_name:=tip \
#     calibration:=tracker_calibration.yaml
# The valves are started last so that Ctrl-C stops them first (the workspace's ros2 launch stops in
# the reverse order of the start): they vent before the tracker goes.
launch:
- arg:
    name: serial_port
    description: the valve microcontroller's serial device, e.g. /dev/ttyACM0
- arg:
    name: mtc_library
    description: the MicronTracker SDK's libMTC.so, e.g. /usr/lib/libMTC.so
- arg:
    name: calibration_dir
    description: the camera's CalibrationFiles folder
- arg:
    name: marker_dir
    description: the folder of marker templates
- arg:
    name: marker_name
    description: the template name of the tip marker, e.g. tip
- arg:
    name: calibration
    description: the camera-to-base params file that ros2 run chordata_driver calibrate wrote
- arg:
    name: namespace
    default: ''
    description: ROS namespace pushed onto both nodes (e.g. arm2)
- arg:
    name: autostart
    default: 'true'
    description: false leaves the valves unconfigured (ros2 lifecycle set /valves configure, then activate)
- group:
  - push-ros-namespace:
      namespace: $(var namespace)
  - node:
      pkg: chordata_driver
      exec: tracker
      name: tracker
      output: screen
      param:
      - from: $(find-pkg-share chordata_driver)/config/tracker.yaml
      - from: $(var calibration)
      - name: backend
        value: mtc
      - name: mtc.library
        value: $(var mtc_library)
      - name: mtc.calibration_dir
        value: $(var calibration_dir)
      - name: mtc.marker_dir
        value: $(var marker_dir)
      - name: mtc.marker_name
        value: $(var marker_name)
  - node:
      pkg: chordata_driver
      exec: valves
      name: valves
      output: screen
      param:
      - from: $(find-pkg-share chordata_driver)/config/valves.yaml
      - name: backend
        value: serial
      - name: serial.port
        value: $(var serial_port)
      - name: autostart
        value: $(var autostart)
