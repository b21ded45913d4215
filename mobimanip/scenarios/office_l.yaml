# A second building, to show that the stages need nothing of the paper's lobby: an office room reached by a
# corridor from the south, an L seen from above. Six reflector posts stand round the room, none in the
# corridor (as in the paper's building, the robot must localize on the scan before it sees a reflector).
# Units: metres, radians; frame: map (x east, y north, z up). Format: see paper_lobby.yaml.
name: office_l

walls:
  thickness: 0.15
  height: 2.6
  segments:
    - [0.0, 0.0, 1.5, 0.0]       # room south, west of the corridor
    - [3.9, 0.0, 8.0, 0.0]       # room south, east of the corridor
    - [8.0, 0.0, 8.0, 7.0]       # room east
    - [8.0, 7.0, 0.0, 7.0]       # room north
    - [0.0, 7.0, 0.0, 0.0]       # room west
    - [1.5, 0.0, 1.5, -10.0]     # corridor west
    - [3.9, 0.0, 3.9, -10.0]     # corridor east
    - [1.5, -10.0, 3.9, -10.0]   # corridor end

obstacles:
  - {name: shelf, center: [0.45, 4.5], size: [0.6, 1.4, 1.8], yaw: 0.0}
  - {name: column, center: [3.6, -5.0], size: [0.4, 0.4, 2.6], yaw: 0.0}
  - {name: printer, center: [7.5, 0.6], size: [0.7, 0.6, 1.1], yaw: 0.0}

desk:
  center: [6.6, 5.4]
  size: [1.2, 0.6, 0.35]
  yaw: 0.0
  color: [0.45, 0.45, 0.50, 1.0]

reflectors:
  radius: 0.04
  height: 1.2
  positions:
    - [1.2, 6.2]
    - [3.3, 6.7]
    - [7.6, 6.0]
    - [7.7, 2.4]
    - [5.4, 0.5]
    - [0.5, 2.6]

start_region: {center: [3.2, 3.0], size: [2.4, 2.0]}
work_area: {center: [4.8, 3.6], size: [1.6, 1.6]}
# Approach-v0 starts in the corridor.
approach_start_region: {center: [2.7, -6.0], size: [0.8, 6.0]}
# Where passers-by walk: the room and the corridor.
people_regions:
  - {center: [4.0, 3.5], size: [7.4, 6.4]}
  - {center: [2.7, -5.0], size: [1.8, 9.0]}
