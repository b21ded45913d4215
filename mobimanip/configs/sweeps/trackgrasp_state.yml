# The TrackGrasp-v0 state rows of the leaderboard that learn from scratch: SAC, and TQC with HER, 3 training
# seeds each, an hour each on a 2-core machine (two trials at a time), then 100 test seeds per trained model.
# Use: mobimanip sweep --config mobimanip/configs/sweeps/trackgrasp_state.yml [--ray local]
out: runs/sweep
results: leaderboard_results
envs:
  - {env: mobimanip/TrackGrasp-v0, variant: state, algos: [sac]}
  - {env: mobimanip/TrackGrasp-v0, variant: state, her: true, algos: [tqc]}
seeds: [0, 1, 2]
max_minutes: 60
episodes: 100
cpus_per_trial: 1
