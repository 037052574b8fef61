# Controller settings tuned for the RBF Koopman model of the paper's state (K-MPC as in the paper's
# Table I: train --kind rbf --paper-state), on top of config/mpc.yaml.  With the latent cost and
# the DK-MPC weights such a model is unstable on the simulator (README, Table I); a heavier
# input-rate penalty and no offset-free term make it track.  (An RBF model of the default state
# tracks best with config/mpc.yaml alone: ./dkmpc bench dynamics.)
#   ros2 run dkmpc_controller mpc --ros-args --params-file .../mpc.yaml --params-file .../kmpc.yaml -p model:=K.npz
#   ros2 run dkmpc_controller evaluate --model K.npz --config .../kmpc.yaml
/**:
  ros__parameters:
    cost: latent
    q: [1.0]
    r: [0.1]
    r_rate: [300.0]
    offset_free: none
    # the latency setting these weights were chosen with
    delay_source: fixed
