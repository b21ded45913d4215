# PPO on top of a localizer (the leaderboard's "learned on a localizer" rows), keyed like ppo.yml, whose values
# these repeat. The env is wrapped (rl-baselines3-zoo's env_wrapper) in LocalizerObservation, the paper's reflector
# AMCL adding its pose estimate to the observation, and in GoalInEstimatedFrame (the target relative to that
# estimate at scales from 4 m to 4 mm), then reduced to what the agent needs (gymnasium's FilterObservation): those
# features for docking; for the approach also the estimate (the route depends on where the robot is) and the scan,
# to keep off people and unmapped boxes. The same views as localizer/sac.yml's learners. mobimanip eval re-applies
# the wrappers to the raw env's observations.
# Use: mobimanip train --algo ppo --config localizer/ppo --env mobimanip/Localization-v0 --out runs/ppo-loc
mobimanip/Localization-v0:
  n_timesteps: 1000000
  max_minutes: 60
  policy: MultiInputPolicy
  n_steps: 1024
  gae_lambda: 0.92
  n_epochs: 20
  policy_kwargs: {log_std_init: -2, ortho_init: false, net_arch: {pi: [256, 256], vf: [256, 256]}}
  env_wrapper:
    - mobimanip.policies.LocalizerObservation: {localizer: reflector-amcl}
    - mobimanip.policies.GoalInEstimatedFrame
    - gymnasium.wrappers.FilterObservation: {filter_keys: [goal_in_estimate]}
mobimanip/Approach-v0:
  n_timesteps: 1000000
  max_minutes: 60
  policy: MultiInputPolicy
  gamma: 0.995
  policy_kwargs: {log_std_init: -1, ortho_init: false, net_arch: {pi: [256, 256], vf: [256, 256]}}
  env_wrapper:
    - mobimanip.policies.LocalizerObservation: {localizer: reflector-amcl}
    - mobimanip.policies.GoalInEstimatedFrame
    - gymnasium.wrappers.FilterObservation: {filter_keys: [pose_estimate, goal_in_estimate, lidar]}
