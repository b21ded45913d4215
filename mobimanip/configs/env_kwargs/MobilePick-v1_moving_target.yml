# MobilePick-v1 (the paper's world) with the named object pushed across the desk at TrackGrasp-v0's 0.05 m/s.
# Use: mobimanip eval --env mobimanip/MobilePick-v1 --policy mobile-pick --env-kwargs MobilePick-v1_moving_target
arm_world: {object_speed: 0.05}
