# RGB-D image observations at 64 x 64 px (for learned policies; the IBVS policies need obs_mode=detection).
# Use: mobimanip train ... or mobimanip eval --env mobimanip/TrackGrasp-v0 --policy MODEL.zip --env-kwargs TrackGrasp-v0_rgbd_64
obs_mode: rgbd
camera_size: [64, 64]
