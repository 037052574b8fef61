"""The DK-MPC controller node, reference trajectories and the paper's experiments."""
