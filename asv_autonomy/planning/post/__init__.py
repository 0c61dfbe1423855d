"""Post-processing of a search's path: refinement on the same objective (:mod:`.refine`), the
lead-in the boat sails onto it (:mod:`.lead_in`), B-spline smoothing (:mod:`.smoothing`) and
ruckig timing (:mod:`.timing`), checked exactly as timed (:mod:`.timed`)."""
