# PPO hyper-parameters, keyed by env id (and, for TrackGrasp-v0, by variant), rl-baselines3-zoo key names.
# Only what differs from stable_baselines3.PPO's defaults is named (tests/test_configs.py checks it), plus
# n_timesteps, policy, env_kwargs and mobimanip's max_minutes (a wall-clock budget). One env, no
# VecNormalize: observations are scaled to [-1, 1] by the env's own bounds (ScaledObservation, see
# sac.yml). The values follow the zoo's PPO settings for single-env continuous-control (MuJoCo/PyBullet)
# tasks: shorter rollouts, gae_lambda 0.92, 20 epochs, a small initial action std (log_std_init -2, in
# the env's action units), no orthogonal init and separate 256-256 actor and critic networks; written
# from memory of the zoo's hyperparams/ppo.yml, not tuned on these envs.
# Use: mobimanip train --algo ppo --env mobimanip/Localization-v0 --out runs/ppo-localization
mobimanip/Localization-v0: &localization
  n_timesteps: 1000000
  max_minutes: 85
  policy: MultiInputPolicy
  n_steps: 1024
  gae_lambda: 0.92
  n_epochs: 20
  policy_kwargs: {log_std_init: -2, ortho_init: false, net_arch: {pi: [256, 256], vf: [256, 256]}}
mobimanip/Approach-v0: &approach
  n_timesteps: 1000000
  max_minutes: 85
  policy: MultiInputPolicy
  gamma: 0.995              # 8 Hz and episodes of a minute or more: a horizon of about 25 s
  policy_kwargs: {log_std_init: -1, ortho_init: false, net_arch: {pi: [256, 256], vf: [256, 256]}}
mobimanip/TrackGrasp-v0: &trackgrasp
  state:
    env_kwargs: {obs_mode: state, control: ee_twist}
    n_timesteps: 1000000
    max_minutes: 85
    policy: MultiInputPolicy
    n_steps: 1024
    gamma: 0.98               # 20 Hz control: a horizon of about 2.5 s
    gae_lambda: 0.92
    n_epochs: 20
    policy_kwargs: {log_std_init: -2, ortho_init: false, net_arch: {pi: [256, 256], vf: [256, 256]}}
  detection:
    env_kwargs: {obs_mode: detection, control: ee_twist}
    n_timesteps: 1000000
    max_minutes: 85
    policy: MultiInputPolicy
    n_steps: 1024
    gamma: 0.98
    gae_lambda: 0.92
    n_epochs: 20
    policy_kwargs: {log_std_init: -2, ortho_init: false, net_arch: {pi: [256, 256], vf: [256, 256]}}
mobimanip/TrackGraspGoal-v0:  # no HER for an on-policy algorithm: the dense goal reward instead
  state:
    env_kwargs: {obs_mode: state, control: ee_twist, reward_type: dense}
    n_timesteps: 1000000
    max_minutes: 85
    policy: MultiInputPolicy
    n_steps: 1024
    gamma: 0.98
    gae_lambda: 0.92
    n_epochs: 20
    policy_kwargs: {log_std_init: -2, ortho_init: false, net_arch: {pi: [256, 256], vf: [256, 256]}}
  detection:
    env_kwargs: {obs_mode: detection, control: ee_twist, reward_type: dense}
    n_timesteps: 1000000
    max_minutes: 85
    policy: MultiInputPolicy
    n_steps: 1024
    gamma: 0.98
    gae_lambda: 0.92
    n_epochs: 20
    policy_kwargs: {log_std_init: -2, ortho_init: false, net_arch: {pi: [256, 256], vf: [256, 256]}}
# The v1 worlds (realism="paper") train with their v0 settings.
mobimanip/Localization-v1: *localization
mobimanip/Approach-v1: *approach
# The whole task (MobilePick) trains with Approach-v0's settings: a minute-long episode at 8 Hz driving, then the
# arm at 20 Hz. Learning it end to end from scratch is not expected on a CPU budget; a learned stage drops into
# the mobile-pick state machine instead (mobile-pick's grasp=MODEL.zip).
mobimanip/MobilePick-v0: *approach
mobimanip/MobilePick-v1: *approach
mobimanip/TrackGrasp-v1: *trackgrasp
