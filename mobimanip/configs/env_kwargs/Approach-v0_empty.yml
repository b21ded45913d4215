# Approach-v0 with nobody about and nothing off the map: global localization, planning and docking alone.
# Use: mobimanip eval --env mobimanip/Approach-v0 --policy navigator --env-kwargs Approach-v0_empty
num_people: 0
num_obstacles: 0
