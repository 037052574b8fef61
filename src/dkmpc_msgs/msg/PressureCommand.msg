# A pressure setpoint for every pneumatic channel of the arm.
# Sent by the controller or the excitation node to the valve driver or the simulator.

# stamp: when the command was computed; frame_id unused.
std_msgs/Header header

# Gauge pressure setpoint per channel, in kPa (the robot's own unit), channel order as wired.
# Chordata has 9 channels (3 segments x 3 bellows, 0-40 kPa); nothing here fixes the count:
# receivers reject a command whose length differs from their channel count.
float64[] pressures_kpa
