"""The rclpy-free code every dkmpc package shares: settings dataclasses, parameter files, --help, message
<-> numpy conversions, the topic names, the arm's geometry."""
