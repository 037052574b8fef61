"""QoS profiles by role: the one place a dkmpc topic's QoS is chosen (ROS glue).

- SENSOR: periodic measurements (tip, pressure state). Best effort, the newest few: a late
  sample is worth less than the next one, and a lost one must never stall the stream.
- COMMAND: pressure commands and the controller status. Reliable with a small depth: every
  command is delivered in order, but a slow subscriber holds at most a few stale ones.
- LATCHED: data a late joiner needs once (the reference path, the model identity).
  Reliable, transient-local, depth 1: the last message is kept for subscribers that join later.
- DIAGNOSTICS: /diagnostics, reliable, as diagnostic_aggregator expects.
"""
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

SENSOR = qos_profile_sensor_data
COMMAND = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
