# TD3 hyper-parameters, keyed by env id (and, for TrackGrasp-v0, by variant), rl-baselines3-zoo key names.
# Only what differs from stable_baselines3.TD3's defaults is named (tests/test_configs.py checks it), plus
# n_timesteps, policy, env_kwargs, the zoo's noise_type / noise_std (Gaussian exploration noise, in SB3's
# rescaled action units where the action bounds are -1 and 1; TD3 explores with none without it) and
# mobimanip's max_minutes (a wall-clock budget). The values follow the zoo's TD3 settings for
# continuous-control PyBullet tasks (gamma 0.98, a 200k buffer, 10k random warm-up steps, normal noise
# of 0.1; SB3's default net_arch [400, 300] is the zoo's), written from memory of the zoo's
# hyperparams/td3.yml, not tuned on these envs. Observations are scaled as for SAC (see sac.yml).
# Use: mobimanip train --algo td3 --env mobimanip/Localization-v0 --out runs/td3-localization
mobimanip/Localization-v0: &localization
  n_timesteps: 1000000
  max_minutes: 85
  policy: MultiInputPolicy
  buffer_size: 100000       # a transition holds two 1440-beam scans: 12 kB, 1.2 GB when full
  learning_starts: 10000
  noise_type: normal
  noise_std: 0.1
mobimanip/Approach-v0: &approach
  n_timesteps: 1000000
  max_minutes: 85
  policy: MultiInputPolicy
  buffer_size: 300000       # a transition holds two 360-beam scans: 3 kB, 0.9 GB when full
  gamma: 0.995              # 8 Hz and episodes of a minute or more: a horizon of about 25 s
  learning_starts: 10000
  noise_type: normal
  noise_std: 0.1
mobimanip/TrackGrasp-v0: &trackgrasp
  state:
    env_kwargs: {obs_mode: state, control: ee_twist}
    n_timesteps: 1000000
    max_minutes: 85
    policy: MultiInputPolicy
    buffer_size: 200000
    gamma: 0.98               # 20 Hz control: a horizon of about 2.5 s
    learning_starts: 10000
    noise_type: normal
    noise_std: 0.1
  detection:
    env_kwargs: {obs_mode: detection, control: ee_twist}
    n_timesteps: 1000000
    max_minutes: 85
    policy: MultiInputPolicy
    buffer_size: 200000
    gamma: 0.98
    learning_starts: 10000
    noise_type: normal
    noise_std: 0.1
mobimanip/TrackGraspGoal-v0:  # goal-conditioned (HER relabels the stored goals; the sparse reward of the env)
  state:
    env_kwargs: {obs_mode: state, control: ee_twist}
    n_timesteps: 1000000
    max_minutes: 85
    policy: MultiInputPolicy
    buffer_size: 200000
    gamma: 0.98
    learning_starts: 10000
    noise_type: normal
    noise_std: 0.1
    replay_buffer_class: HerReplayBuffer
    replay_buffer_kwargs: {n_sampled_goal: 4, goal_selection_strategy: future}
  detection:
    env_kwargs: {obs_mode: detection, control: ee_twist}
    n_timesteps: 1000000
    max_minutes: 85
    policy: MultiInputPolicy
    buffer_size: 200000
    gamma: 0.98
    learning_starts: 10000
    noise_type: normal
    noise_std: 0.1
    replay_buffer_class: HerReplayBuffer
    replay_buffer_kwargs: {n_sampled_goal: 4, goal_selection_strategy: future}
# The v1 worlds (realism="paper") train with their v0 settings.
mobimanip/Localization-v1: *localization
mobimanip/Approach-v1: *approach
# The whole task (MobilePick) trains with Approach-v0's settings: a minute-long episode at 8 Hz driving, then the
# arm at 20 Hz. Learning it end to end from scratch is not expected on a CPU budget; a learned stage drops into
# the mobile-pick state machine instead (mobile-pick's grasp=MODEL.zip).
mobimanip/MobilePick-v0: *approach
mobimanip/MobilePick-v1: *approach
mobimanip/TrackGrasp-v1: *trackgrasp
