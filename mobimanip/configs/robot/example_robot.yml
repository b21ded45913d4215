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

base_frame: base_link      # the odometry's child_frame_id
odom_frame: odom           # the odometry's frame_id
laser_frame: laser         # the scan's and the reflectors' frame_id

prior:                     # the robot's own files, as an env's prior_knowledge(): what the policies load
  map_yaml: maps/lobby/map.yaml            # map_server files of the mapping run (Gmapping or `mobimanip map`)
  landmarks: maps/lobby/reflectors.yaml    # the reflector survey
  lidar: nav350.yaml                       # the scanner's published geometry (mobimanip.lidar_info format)

max_linear_speed: 0.3      # tighter than the stage's limits for a first run, m/s
max_angular_speed: 0.6     # rad/s
watchdog_timeout: 0.2      # s without a scan: zero twists
connect_timeout: 5.0       # s for the connection and the first message on each topic
