# Localization-v0 without odometry, slip or start-guess noise: dead reckoning alone then docks within the
# success bounds (a sanity check of the navigator, not of a localizer).
# Use: mobimanip eval --env mobimanip/Localization-v0 --policy dead-reckoning --env-kwargs Localization-v0_noise_free
initial_pose_std: [0.0, 0.0, 0.0]
odometry_alphas: [0.0, 0.0, 0.0, 0.0]
slip_std: [0.0, 0.0]
