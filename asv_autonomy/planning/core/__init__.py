"""The paper's RA-RRT*, split the way OMPL splits a planner (docs/decisions/200-planning-in-layers.md).

* :mod:`.problem`   - ProblemDefinition: start, goal region, bounds, schedule start, speed.
* :mod:`.cfg`       - the compiled kernels' parameters: the core's fields and those the rules contribute.
* :mod:`.validity`  - hard constraints of an edge: bounds, land clearance, target domains at the
  predicted time, the hard risk limit - and the rules' checks, composed statically (numba).
* :mod:`.objective` - J = alpha*D + (1-alpha)*beta*B: the cost of an edge, of a polyline and of a
  sampled curve, written once.
* :mod:`.sampler`   - uniform over navigable water, thinned where the risk map is high, goal bias.
* :mod:`.tree`      - the tree; ``RARRTStar.solve(termination)`` grows it in compiled chunks.

The rules (start cone, turning circle, passing sides, escape, ...) live in
:mod:`asv_autonomy.planning.rules`; each contributes Cfg fields and, where it must act inside
the inner loop, a compiled check the core calls.
"""
