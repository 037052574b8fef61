"""The ROS glue every dkmpc node uses (see README.md)."""
