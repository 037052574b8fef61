# What the valves are doing, reported by the valve driver or the simulator.

# stamp: when the pressures were measured.
std_msgs/Header header

# Measured gauge pressure per channel, kPa (after the valves' lag).
float64[] pressures_kpa

# Setpoint being applied per channel, kPa (after clamping and rate limiting).
float64[] setpoints_kpa

# True while all channels are commanded to 0 kPa for safety (watchdog, deactivate, error).
bool vented

# Short human-readable status, e.g. "ok", "watchdog: no command for 0.35 s", "rejected: NaN".
string status
