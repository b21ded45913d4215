# A target at 0.2 m/s in the paper's world (late detections, the calibration off by its residuals).
# Use: mobimanip eval --env mobimanip/TrackGrasp-v1 --policy ibvs-predictive --env-kwargs TrackGrasp-v1_fast_target
object_speed: 0.2
