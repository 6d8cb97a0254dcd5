# MoveIt's IK for the arm group. KDL is in every MoveIt install; the arm's own analytic IK
# (vs6577_kinematics.ik, eight branches) is not a MoveIt plugin.
vs6577_arm:
  kinematics_solver: kdl_kinematics_plugin/KDLKinematicsPlugin
  kinematics_solver_search_resolution: 0.005
  kinematics_solver_timeout: 0.05
