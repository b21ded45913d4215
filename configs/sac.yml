# SAC hyper-parameters, keyed by env id and then by variant (rl-baselines3-zoo style). Each variant names
# its env kwargs; the rest are stable_baselines3.SAC arguments. Observations are scaled to [-1, 1] by the
# env's own bounds (mobimanip.envs.wrappers.ScaledObservation); the adapter re-applies it at eval time.
# Use: mobimanip train --algo sac --env mobimanip/TrackGrasp-v0 --variant state --out runs/sac-state
mobimanip/TrackGrasp-v0:
  state:
    env_kwargs: {obs_mode: state, control: ee_twist}
    n_timesteps: 1000000      # the time budget below usually ends training first on 2 cores
    max_minutes: 85
    policy: MultiInputPolicy
    learning_rate: 3.0e-4
    buffer_size: 1000000
    batch_size: 256
    gamma: 0.98               # 20 Hz control: a horizon of about 2.5 s
    tau: 0.02
    learning_starts: 5000
    train_freq: 1
    gradient_steps: 1
    policy_kwargs: {net_arch: [256, 256]}
  detection:
    env_kwargs: {obs_mode: detection, control: ee_twist}
    n_timesteps: 1000000
    max_minutes: 85
    policy: MultiInputPolicy
    learning_rate: 3.0e-4
    buffer_size: 1000000
    batch_size: 256
    gamma: 0.98
    tau: 0.02
    learning_starts: 5000
    train_freq: 1
    gradient_steps: 1
    policy_kwargs: {net_arch: [256, 256]}
