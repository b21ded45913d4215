# The paper's reflector-enhanced AMCL (Algorithm 1), keyed by env id: a reference copy of the defaults, to
# edit. `amcl:` as in amcl.yml; `reflector:` takes mobimanip.classical.reflector_amcl.ReflectorAMCLParams
# fields (Eq. 3-8 settings). Every value here EQUALS the default the `reflector-amcl` policy uses without
# this file (DOCKING_AMCL and the ReflectorAMCLParams defaults; tests/test_configs.py proves it).
# Use: mobimanip eval --env mobimanip/Localization-v0 --policy reflector-amcl --policy-kwargs reflector-amcl
mobimanip/Localization-v0:
  seed: 0
  amcl:
    update_min_d: 0.02
    update_min_a: 0.02
  reflector:
    alpha: 154.0          # Eq. 6
    beta: 1.0             # Eq. 6
    lam: 1.0              # Eq. 7, in standard deviations of mu_G
    bearing_sigma: 0.01   # Eq. 4, rad
    injection_threshold: 0.01  # Eq. 8
    match_tolerance: 0.05 # triangle matching, m
