# A target that wanders: its heading diffuses (turn_std, rad/sqrt(s)) instead of holding a straight line.
# Use: mobimanip eval --env mobimanip/TrackGrasp-v0 --policy ibvs-predictive --env-kwargs TrackGrasp-v0_random_walk
motion: random_walk
object_speed: 0.1
