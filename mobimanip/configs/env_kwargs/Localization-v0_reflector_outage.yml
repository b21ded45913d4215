# The Fig. 10 setting of `mobimanip reproduce localization`: at most 2 reflectors are reported from 6 s to
# 14 s of the episode ([start_s, end_s, max_visible]), on drives of 6-8 m so that the outage falls mid-drive.
# Use: mobimanip eval --env mobimanip/Localization-v0 --policy reflector-amcl --env-kwargs Localization-v0_reflector_outage
reflector_blackouts: [[6.0, 14.0, 2]]
distance_range: [6.0, 8.0]
