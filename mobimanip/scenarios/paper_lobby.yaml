# The paper's scene (Figs. 1 and 8): a corridor opening into a lobby; the work area in the lobby is
# surrounded by nine laser reflectors; a 350 mm desk carries the seven objects of Fig. 11.
# Copy this file to describe another building. Units: metres, radians, kilograms; frame: map
# (x east, y north, z up). Colours are RGBA in [0, 1]. Names are letters, digits, '_' and '-'.
# The loader (mobimanip/sim/scenario.py) checks that the regions, desk, posts and furniture stand inside
# the walls' bounding box, and that sizes are plausible for the robot (its MAX_* bounds say why).
name: paper_lobby

walls:
  thickness: 0.15
  height: 2.5
  # Wall centre lines as [x0, y0, x1, y1].
  segments:
    - [0.0, 0.0, 12.0, 0.0]      # lobby south
    - [12.0, 0.0, 12.0, 10.0]    # lobby east
    - [12.0, 10.0, 0.0, 10.0]    # lobby north
    - [0.0, 0.0, 0.0, 3.8]       # lobby west, below the corridor
    - [0.0, 6.2, 0.0, 10.0]      # lobby west, above the corridor
    - [-14.0, 3.8, 0.0, 3.8]     # corridor south
    - [-14.0, 6.2, 0.0, 6.2]     # corridor north
    - [-14.0, 3.8, -14.0, 6.2]   # corridor end

# Furniture and fittings that the lidar sees: boxes with centre [x, y], size [sx, sy, sz], yaw.
obstacles:
  - {name: pillar, center: [2.6, 8.6], size: [0.5, 0.5, 2.5], yaw: 0.0}
  - {name: cabinet, center: [11.55, 7.0], size: [0.6, 1.6, 1.0], yaw: 0.0}
  - {name: bench, center: [3.0, 0.45], size: [1.8, 0.5, 0.45], yaw: 0.0}
  - {name: planter, center: [-6.0, 5.85], size: [0.6, 0.4, 0.8], yaw: 0.0}

# Glossy faces where the scanner may see a spurious reflector (the v1 worlds; material: glass or steel, whose
# specular lobe widths mobimanip/sim/scenario.py states). Each trace lies on a face the lidar sees.
glossy:
  - {name: glass_door, segment: [8.6, 0.075, 9.8, 0.075], material: glass}   # in the lobby's south wall
  - {name: cabinet_side, segment: [11.25, 6.2, 11.25, 7.8], material: steel}  # the steel cabinet's west side

desk:
  center: [9.6, 4.0]
  size: [0.6, 1.2, 0.35]   # 350 mm high (Sec. 4.2.1)
  yaw: 0.0
  color: [0.55, 0.40, 0.25, 1.0]

reflectors:
  radius: 0.04      # cylindrical posts, 80 mm diameter
  height: 1.2
  # Ids are list positions. The layout is irregular on purpose: the closest two of its 84
  # triangles differ by 0.33 m in some side, so triangle matching cannot confuse them.
  positions:
    - [5.83, 1.89]
    - [7.90, 0.94]
    - [11.86, 1.41]
    - [11.06, 4.94]
    - [10.21, 7.91]
    - [8.54, 9.51]
    - [5.81, 8.64]
    - [3.75, 6.98]
    - [5.39, 2.99]

# Where the robot may start and where localization targets are drawn (axis-aligned boxes).
start_region: {center: [3.8, 5.0], size: [4.0, 6.0]}
work_area: {center: [7.6, 4.0], size: [2.0, 3.0]}
# Where Approach-v0's robot starts (optional; absent = start_region): the corridor, as the paper's robot does
# before it crosses the lobby to the work area (Sec. 4.2.2, Fig. 8). The corridor (x -14..0, walls at y 3.8
# and 6.2) has no reflectors, so the robot leaves it on odometry and lidar alone. The region keeps about 1 m off
# the corridor's dead end and the lobby opening and stays between the walls' inner faces; the planter at
# (-6, 5.85) cuts into its north edge, so a start sampler must still check the robot's clearance.
approach_start_region: {center: [-7.0, 5.0], size: [12.0, 1.4]}
# people_regions (optional): a list of regions ({center, size}) where passers-by pick their goals; absent or
# empty = anywhere in the free space (the lobby and the corridor here).

# The seven objects of Fig. 11 on the desk; [x, y] relative to the desk centre.
# shape: cylinder (radius, height), sphere (radius) or box (size).
objects:
  - {name: yida_bottle, shape: cylinder, radius: 0.034, height: 0.100, mass: 0.12,
     color: [0.10, 0.60, 0.25, 1.0], offset: [-0.15, -0.45]}
  - {name: yellow_glue, shape: cylinder, radius: 0.013, height: 0.110, mass: 0.04,
     color: [0.95, 0.85, 0.10, 1.0], offset: [-0.15, -0.25]}
  - {name: tennis_ball, shape: sphere, radius: 0.0335, mass: 0.058,
     color: [0.80, 0.90, 0.20, 1.0], offset: [-0.15, -0.05]}
  - {name: cube, shape: box, size: [0.05, 0.05, 0.05], mass: 0.10,
     color: [0.85, 0.15, 0.15, 1.0], offset: [-0.15, 0.15]}
  - {name: water_bottle, shape: cylinder, radius: 0.033, height: 0.210, mass: 0.52,
     color: [0.60, 0.80, 0.95, 1.0], offset: [-0.15, 0.35]}
  - {name: stick, shape: cylinder, radius: 0.011, height: 0.200, mass: 0.03,
     color: [0.10, 0.25, 0.85, 1.0], offset: [0.05, -0.35]}
  - {name: paper_cup, shape: cylinder, radius: 0.036, height: 0.090, mass: 0.01,
     color: [0.95, 0.95, 0.92, 1.0], offset: [0.05, 0.25]}
