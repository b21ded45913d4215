# A robot profile for `mobimanip run --backend ros --profile FILE` (see docs/real_robot.md).
# Every key is shown; a profile only needs `host` and `prior`. Paths are relative to this file.

host: robot.local          # the rosbridge server on the robot; the backend connects out to it and never listens
port: 9090
secure: true               # wss:// (rosbridge_server with certfile/keyfile)
secret_env: MOBIMANIP_ROSAUTH   # rosauth's secret from this environment variable (or secret_file: ~/.mobimanip/rosauth)
ros_version: 1             # 1 or 2: the header's stamp fields and the message type names differ

topics:                    # role: topic name and message type
  cmd_vel: {name: /cmd_vel, type: geometry_msgs/Twist}
  odom: {name: /odom, type: nav_msgs/Odometry}
  scan: {name: /scan, type: sensor_msgs/LaserScan}
  reflectors: {name: /nav350/reflectors, type: geometry_msgs/PoseArray}   # reflector centres, scanner frame
  # the arm (MobilePick's desk part; a base stage needs none of these)
  joint_states: {name: /joint_states, type: sensor_msgs/JointState}       # the UR5e's joints and the finger gap
  joint_velocity: {name: /joint_group_vel_controller/command, type: std_msgs/Float64MultiArray}  # ur_robot_driver, rad/s
  gripper: {name: /gripper/command, type: control_msgs/GripperCommand}    # finger gap (m) and force (N)
  color: {name: /camera/color/image_raw, type: sensor_msgs/Image}        # rgb8 or bgr8
  depth: {name: /camera/aligned_depth_to_color/image_raw, type: sensor_msgs/Image}  # 16UC1 mm or 32FC1 m, aligned
  park: {name: /mobimanip/park, type: std_msgs/Bool}                      # true: hold the base, the arm acts
  parked: {name: /mobimanip/parked, type: std_msgs/Bool}                  # the base's parking mode, as the robot reports it

base_frame: base_link      # the odometry's child_frame_id
odom_frame: odom           # the odometry's frame_id
laser_frame: laser         # the scan's and the reflectors' frame_id
camera_frame: camera_color_optical_frame   # the images' frame_id (the depth aligned to the colour image)
arm_joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
gripper_joint: finger_gap  # the joint_states entry holding the finger gap, m

prior:                     # the robot's own files, as an env's prior_knowledge(): what the policies load
  map_yaml: maps/lobby/map.yaml            # map_server files of the mapping run (Gmapping or `mobimanip map`)
  landmarks: maps/lobby/reflectors.yaml    # the reflector survey
  lidar: nav350.yaml                       # the scanner's published geometry (mobimanip.lidar_info format)
  camera_info: d435i_color.yaml            # the wrist camera's calibration (ROS camera_info YAML), for MobilePick

max_linear_speed: 0.3      # tighter than the stage's limits for a first run, m/s
max_angular_speed: 0.6     # rad/s
watchdog_timeout: 0.2      # s without a scan: zero twists
connect_timeout: 5.0       # s for the connection and the first message on each topic
