# Approach-v1 with twice the passers-by and unmapped boxes of the default (6 people, 4 boxes).
# Use: mobimanip eval --env mobimanip/Approach-v1 --policy navigator --env-kwargs Approach-v1_crowded
num_people: 6
num_obstacles: 4
