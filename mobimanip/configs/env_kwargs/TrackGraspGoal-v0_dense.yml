# The dense goal reward: minus the distance (m) from the object's centre to the upward ray from the lift point
# (the default is the sparse reward: -1 until the object is within 2 cm of it, then 0), on the detector's
# observation (the default is state).
# Use: gym.make("mobimanip/TrackGraspGoal-v0", **mobimanip.training.evaluate.load_env_kwargs("TrackGraspGoal-v0_dense")),
#      or --env-kwargs TrackGraspGoal-v0_dense with mobimanip eval
reward_type: dense
obs_mode: detection
