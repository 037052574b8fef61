"""The verbs of the workspace's minimal `ros2` (tools/bin/ros2) beyond run and pkg: topic, node, bag.

Each prints what ros2cli prints for the same command, so what a user reads in ROS 2 docs and
answers applies; they need only rclpy and rosbags (the pip venv), and no daemon: each call
makes a hidden node, waits for discovery (--spin-time) and answers.
"""
