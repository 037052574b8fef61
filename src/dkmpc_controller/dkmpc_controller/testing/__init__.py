"""Test doubles of the controller (no rclpy): an in-memory stand-in for a trained model.
Not imported by production code."""
