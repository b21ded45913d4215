# A target at 0.2 m/s (the default is 0.05 m/s): above the 0.1 m/s up to which the paper tracks reliably.
# Use: mobimanip eval --env mobimanip/TrackGrasp-v0 --policy ibvs-predictive --env-kwargs TrackGrasp-v0_fast_target
object_speed: 0.2
