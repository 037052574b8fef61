"""Drivers of the real Chordata arm: the MicronTracker tracker node and the nine-channel valve driver."""
