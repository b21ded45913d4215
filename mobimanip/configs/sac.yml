# SAC hyper-parameters, keyed by env id (and, for TrackGrasp-v0, by variant), rl-baselines3-zoo key names.
# Only what differs from stable_baselines3.SAC's defaults is named (tests/test_configs.py checks it), plus
# n_timesteps, policy, env_kwargs and mobimanip's max_minutes (a wall-clock budget; training ends at
# whichever limit comes first). The values follow the zoo's SAC settings for continuous-control PyBullet
# tasks (gamma 0.98, tau 0.02, a warm-up of random steps), written from memory of the zoo's hyperparams/
# sac.yml, not tuned on these envs. Observations are scaled to [-1, 1] by the env's own bounds
# (mobimanip.envs.wrappers.ScaledObservation, which stands in for the zoo's `normalize`); the SB3 adapter
# re-applies it at eval time.
# Use: mobimanip train --algo sac --env mobimanip/TrackGrasp-v0 --variant state --out runs/sac-state
mobimanip/Localization-v0: &localization
  n_timesteps: 1000000
  max_minutes: 85
  policy: MultiInputPolicy
  buffer_size: 100000       # a transition holds two 1440-beam scans: 12 kB, 1.2 GB when full
                            # (SB3's default gamma 0.99 at 8 Hz: a horizon of about 12 s)
  tau: 0.02
  learning_starts: 5000
mobimanip/Approach-v0: &approach
  n_timesteps: 1000000
  max_minutes: 85
  policy: MultiInputPolicy
  buffer_size: 300000       # a transition holds two 360-beam scans: 3 kB, 0.9 GB when full
  gamma: 0.995              # 8 Hz and episodes of a minute or more: a horizon of about 25 s
  tau: 0.02
  learning_starts: 5000
mobimanip/TrackGrasp-v0: &trackgrasp
  state:
    env_kwargs: {obs_mode: state, control: ee_twist}
    n_timesteps: 1000000      # the time budget below usually ends training first on 2 cores
    max_minutes: 85
    policy: MultiInputPolicy
    gamma: 0.98               # 20 Hz control: a horizon of about 2.5 s
    tau: 0.02
    learning_starts: 5000
  detection:
    env_kwargs: {obs_mode: detection, control: ee_twist}
    n_timesteps: 1000000
    max_minutes: 85
    policy: MultiInputPolicy
    gamma: 0.98
    tau: 0.02
    learning_starts: 5000
mobimanip/TrackGraspGoal-v0:  # goal-conditioned (HER relabels the stored goals; the sparse reward of the env)
  state:
    env_kwargs: {obs_mode: state, control: ee_twist}
    n_timesteps: 1000000
    max_minutes: 85
    policy: MultiInputPolicy
    gamma: 0.98
    tau: 0.02
    learning_starts: 5000
    replay_buffer_class: HerReplayBuffer
    replay_buffer_kwargs: {n_sampled_goal: 4, goal_selection_strategy: future}
  detection:
    env_kwargs: {obs_mode: detection, control: ee_twist}
    n_timesteps: 1000000
    max_minutes: 85
    policy: MultiInputPolicy
    gamma: 0.98
    tau: 0.02
    learning_starts: 5000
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
