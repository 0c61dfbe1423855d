"""Planning: problem, validity, objective, sampler, RA-RRT*, grid reference, smoothing, timing."""
