# AMCL policy kwargs, keyed by env id. `amcl:` takes nav2 amcl parameter names, so the values of a
# nav2 YAML (its `amcl: ros__parameters:` block) carry over. Only what differs from the defaults in
# mobimanip/policies/localizing.py (DOCKING_AMCL) needs to be here; these repeat them for reference.
# Use: mobimanip eval --env mobimanip/Localization-v0 --policy amcl --policy-kwargs configs/amcl.yml
mobimanip/Localization-v0:
  seed: 0
  amcl:
    min_particles: 500
    max_particles: 2000
    update_min_d: 0.02
    update_min_a: 0.02
    alpha1: 0.005
    alpha2: 0.002
    alpha3: 0.005
    alpha4: 0.002
    recovery_alpha_slow: 0.001
    recovery_alpha_fast: 0.1
    z_hit: 0.5
    z_rand: 0.5
    sigma_hit: 0.2
    laser_likelihood_max_dist: 2.0
    max_beams: 60
