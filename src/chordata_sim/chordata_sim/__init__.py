"""A physically grounded simulator of the Chordata soft arm that stands in for its hardware."""
