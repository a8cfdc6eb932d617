"""Training data, training and evaluation of the monocular depth network (imports vehicle/ and avoidance/)."""
