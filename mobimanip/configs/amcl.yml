# AMCL policy kwargs, keyed by env id: a reference copy of the defaults, to edit. `amcl:` takes nav2 amcl
# parameter names, so the values of a nav2 YAML (its `amcl: ros__parameters:` block) carry over.
# Every value here EQUALS the default the `amcl` policy uses without this file: DOCKING_AMCL in
# mobimanip/policies/localizing.py over nav2's defaults in mobimanip.classical.amcl.AMCLParams
# (tests/test_configs.py proves it). The defaults live there; change a copy of this file, not the code.
# Use: mobimanip eval --env mobimanip/Localization-v0 --policy amcl --policy-kwargs amcl
#      (a shipped name, or the path of your edited copy)
mobimanip/Localization-v0:
  seed: 0
  amcl:
    min_particles: 500
    max_particles: 2000
    update_min_d: 0.02
    update_min_a: 0.02
    alpha1: 0.05
    alpha2: 0.05
    alpha3: 0.05
    alpha4: 0.05
    recovery_alpha_slow: 0.001
    recovery_alpha_fast: 0.1
    z_hit: 0.5
    z_rand: 0.5
    sigma_hit: 0.2
    laser_likelihood_max_dist: 2.0
    max_beams: 60
