# A Table 3 cell: the "dark" light preset with the object standing still (the detection's recall falls
# with the target's contrast).
# Use: mobimanip eval --env mobimanip/TrackGrasp-v0 --policy ibvs --env-kwargs TrackGrasp-v0_dark
lighting: dark
object_speed: 0.0
