# SAC/TQC on TrackGrasp-v0's detection with a memory of it (mobimanip.envs.wrappers.DetectionMemory): the last valid
# detection, the joints it was seen from and its age, so that the learner still knows where the target was once it
# has left the wrist camera's view at close range. Otherwise sac.yml's detection entry.
# Use: mobimanip dagger --env mobimanip/TrackGrasp-v0 --expert state-servo --config memory/sac --variant detection
mobimanip/TrackGrasp-v0:
  detection:
    env_kwargs: {obs_mode: detection, control: ee_twist}
    n_timesteps: 1000000
    max_minutes: 85
    policy: MultiInputPolicy
    gamma: 0.98
    tau: 0.02
    learning_starts: 5000
    env_wrapper: [mobimanip.envs.wrappers.DetectionMemory]
