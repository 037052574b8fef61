"""Deep Koopman and RBF Koopman models of the arm: data collection, training from bags, scoring, the encoder service."""
