"""Test doubles of the driver (no rclpy): a fake valve MCU on a pty with its own codec, faults on
the wire, and the real firmware built for this PC.  Not imported by production code."""
