# Controller settings for a DK-MPC model of the paper's state (the tip alone: train --paper-state),
# on top of config/mpc.yaml: the paper's latent cost (Eq. 11) with the weights chosen on it.
# The default tip cost with its higher weight drives such a model unstable (steps overshoot by
# tens of mm: docs/results.md, "The state").
#   ros2 run dkmpc_controller mpc --ros-args --params-file .../mpc.yaml --params-file .../paper_state.yaml -p model:=M.npz
#   ros2 run dkmpc_controller evaluate --model M.npz --config .../paper_state.yaml
/**:
  ros__parameters:
    cost: latent
    q: [1.0]
    r_rate: [3.0]
    # the observer (offset_free: kalman, the default) weighs the tip through the readout, which the
    # latent cost does not use: the reference integral, on the latency setting it was tuned with
    offset_free: integral
    delay_source: fixed
    integral_gain: 0.1
