# One control step of an MPC controller.

# stamp: when the step ran.
std_msgs/Header header

# Which controller ran, e.g. "dkmpc" or "kmpc", with the model id in the text if useful.
string controller

# Wall time of the QP solve alone, seconds.
float64 solve_time_s
# Wall time of the whole step (encode + QP + clip + publish), seconds.
float64 step_time_s

# Solver iterations of this step and the solver's status text ("solved", "max_iter", "fallback: ...").
uint32 qp_iterations
string qp_status

# Euclidean distance between the measured tip and the current reference point, metres.
float64 tracking_error_m

# Optimal objective value of the QP (model units).
float64 cost

# Whether a tip pose and a reference arrived recently enough to be used.
bool pose_fresh
bool reference_fresh
