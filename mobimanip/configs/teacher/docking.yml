# The docking navigators as DAgger teachers (mobimanip dagger --expert-kwargs teacher/docking), keyed by env id:
# the controller decides its phase from the current estimate alone (GoToPoseController's memoryless), so that the
# label of a state the learner drove into does not depend on the teacher's history (a latched stop, a redrive
# count). Its tolerances are wider than the reference's 2 mm and 0.3 degrees, inside Localization-v0's 1.1 cm and
# 1 degree with room for the estimate's error (reflector AMCL: 0.16 cm, 0.13 degrees mean on the test seeds), so
# that the learner has a region around the target where the label is "stand still" to learn.
# Use: mobimanip dagger --env mobimanip/Localization-v0 --expert reflector-amcl --expert-kwargs teacher/docking ...
mobimanip/Localization-v0:
  controller: {memoryless: true, position_tolerance: 0.005, heading_tolerance: 0.0087}  # m, rad (0.5 degrees)
