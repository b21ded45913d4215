# Localization-v1 with six passers-by in the lobby (the paper's world has three): more outages of the reflectors.
# Use: mobimanip eval --env mobimanip/Localization-v1 --policy reflector-amcl --env-kwargs Localization-v1_crowded
num_people: 6
