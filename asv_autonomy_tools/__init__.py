"""asv-autonomy's tools: the closed-loop demo, the benchmarks and campaigns, offline planning
and plots, experiments and replay.  They compose the product (``asv_autonomy``) and our
simulator (``sim_bridge``); the product never imports them."""
