# MobilePick-v0 as a robot serves it: the UR driver takes joint velocities, and the camera sends frames, on which the
# learned detector (shipped, trained on the simulator's renders) finds the named object. What `mobimanip run
# --backend ros|loopback` and a MobilePick bag need.
# Use: mobimanip record --format ros1 --env mobimanip/MobilePick-v0 --policy mobile-pick --env-kwargs MobilePick-v0_robot --episodes 1 --seed 100 --out bags
#      mobimanip run --backend rosbag --bag bags/MobilePick-v0_mobile-pick_seed100.bag --env mobimanip/MobilePick-v0 --policy mobile-pick
arm_world: {control: joint_velocity, detector: learned}
