# Parameters of `ros2 run chordata_driver valves` (see the package README for every parameter).
# The device has no default: give backend (and serial.port or modbus.host), e.g.
#   ros2 run chordata_driver valves --ros-args --params-file config/valves.yaml \
#     -p backend:=serial -p serial.port:=/dev/ttyACM0 -p autostart:=true
valves:
  ros__parameters:
    # backend: serial | modbus | null           (required)
    autostart: false
    n_channels: 9
    limits:
      min_kpa: [0.0]          # one value for every channel, or n_channels values
      max_kpa: [40.0]
    max_rate_kpa_s: 200.0
    watchdog_timeout_s: 0.25  # 5 periods of the 20 Hz controller
    max_step_dt_s: 0.1
    rate_hz: 50.0
    write_on_command: true
    command_topic: chordata/pressure_cmd
    state_topic: chordata/pressure_state
    diagnostics_period_s: 1.0
    reconnect_interval_s: 0.5 # a vanished device (unplugged, server down) is reopened this often
    serial:
      # port: /dev/ttyACM0    (required for backend serial)
      baudrate: 115200
      ack_timeout_s: 0.02
      retries: 2
    modbus:
      mode: tcp
      # host: 192.168.0.10    (required for mode tcp)
      port: 502
      # serial_port: /dev/ttyUSB0   (required for mode rtu)
      baudrate: 19200
      device_id: 1
      setpoint_address: 0
      measured_address: 0
      measured_kind: input
      scale: 100.0
      timeout_s: 0.5
