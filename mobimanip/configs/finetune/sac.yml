# SAC fine-tuning from a behaviour-cloned actor (mobimanip train --init-from ... --demos ...), keyed like sac.yml.
# It differs from sac.yml in one value: the entropy coefficient starts at 0.01 instead of SAC's 1.0 (still learned,
# "auto"). The cloned actor's entropy is low and the per-step rewards are of order 1; an initial coefficient of 1
# makes the entropy bonus dominate the first updates and undoes the clone (measured: the first fine-tuning run on
# TrackGrasp-v0 detection fell from the clone's 0.15-0.25 dev-seed success to 0 of its first 20 episodes).
# Use: mobimanip train --algo sac --config finetune/sac --env mobimanip/TrackGrasp-v0 --variant detection \
#        --init-from runs/bc-detection --demos DATASET --out runs/bc-sac-detection
mobimanip/TrackGrasp-v0:
  state:
    env_kwargs: {obs_mode: state, control: ee_twist}
    n_timesteps: 1000000
    max_minutes: 85
    policy: MultiInputPolicy
    gamma: 0.98
    tau: 0.02
    ent_coef: auto_0.01
  detection:
    env_kwargs: {obs_mode: detection, control: ee_twist}
    n_timesteps: 1000000
    max_minutes: 85
    policy: MultiInputPolicy
    gamma: 0.98
    tau: 0.02
    ent_coef: auto_0.01
