# MoveIt executes on the driver's action: /<controller_name>/follow_joint_trajectory, with the
# driver's default controller_name (vs6577_arm_controller). A driver in a namespace or with
# another controller_name needs the same name here.
moveit_controller_manager: moveit_simple_controller_manager/MoveItSimpleControllerManager
moveit_simple_controller_manager:
  controller_names:
    - vs6577_arm_controller
  vs6577_arm_controller:
    type: FollowJointTrajectory
    action_ns: follow_joint_trajectory
    default: true
    joints:
      - joint_1
      - joint_2
      - joint_3
      - joint_4
      - joint_5
      - joint_6
trajectory_execution:
  allowed_execution_duration_scaling: 1.2
  allowed_goal_duration_margin: 0.5
  allowed_start_tolerance: 0.01
