# MobilePick-v0 with the named object pushed across the desk at TrackGrasp-v0's 0.05 m/s (the default stands still,
# as in the paper's Table 4): the dynamic tracking grasp at the end of the whole task.
# Use: mobimanip eval --env mobimanip/MobilePick-v0 --policy mobile-pick --env-kwargs MobilePick-v0_moving_target
arm_world: {object_speed: 0.05}
