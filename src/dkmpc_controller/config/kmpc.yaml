# Controller settings tuned for the RBF Koopman model (K-MPC), on top of config/mpc.yaml.
# The defaults were chosen on DK-MPC; with them K-MPC is unstable on the simulator (README,
# Table I).  A heavier input-rate penalty and no offset-free term make it track:
#   ros2 run dkmpc_controller mpc --ros-args --params-file .../mpc.yaml --params-file .../kmpc.yaml -p model:=K.npz
#   ros2 run dkmpc_controller evaluate --model K.npz --config .../kmpc.yaml
mpc:
  ros__parameters:
    r: [0.1]
    r_rate: [300.0]
    offset_free: none
