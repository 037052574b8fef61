"""The Koopman models: the model class and its file format, the liftings, the state, scaling, the deep
network and its losses, and the steps after a fit (a stable A, the tip readout, the residual covariance)."""
