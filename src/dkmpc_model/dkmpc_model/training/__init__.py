"""Training: the pipeline from bags to a model file, the deep and RBF fits, scoring."""
