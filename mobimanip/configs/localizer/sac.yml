# SAC/TQC actors on top of a localizer, for learners that imitate (mobimanip dagger / bc) rather than explore:
# the env is wrapped (rl-baselines3-zoo's env_wrapper) in LocalizerObservation, the paper's reflector AMCL adding its
# pose estimate to the observation, then in GoalInEstimatedFrame, which shows the target relative to that estimate
# at scales from 4 m down to 4 mm (map-frame poses scaled to unit range cannot resolve the 1.1 cm docking
# tolerance), and is reduced to those features (gymnasium's FilterObservation). mobimanip eval re-applies all three
# to the raw env's observations.
# Use: mobimanip dagger --env mobimanip/Localization-v0 --expert reflector-amcl --config localizer/sac --out runs/x
mobimanip/Localization-v0:
  n_timesteps: 200000
  max_minutes: 60
  policy: MultiInputPolicy
  policy_kwargs: {net_arch: [256, 256]}
  env_wrapper:
    - mobimanip.policies.LocalizerObservation: {localizer: reflector-amcl}
    - mobimanip.policies.GoalInEstimatedFrame
    - gymnasium.wrappers.FilterObservation: {filter_keys: [goal_in_estimate]}
mobimanip/Approach-v0:
  n_timesteps: 200000
  max_minutes: 60
  policy: MultiInputPolicy
  policy_kwargs: {net_arch: [256, 256]}
  env_wrapper:  # the estimate itself too (the route through the building depends on where the robot is), and the scan
    - mobimanip.policies.LocalizerObservation: {localizer: reflector-amcl}
    - mobimanip.policies.GoalInEstimatedFrame
    - gymnasium.wrappers.FilterObservation: {filter_keys: [pose_estimate, goal_in_estimate, lidar]}
