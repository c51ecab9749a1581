cmake_minimum_required(VERSION 3.8)
project(piezo_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Command.msg"
  "msg/ControlMode.msg"
  "msg/ControllerState.msg"
  "msg/ForceEstimate.msg"
  "msg/GraspPhase.msg"
  "msg/GraspScheme.msg"
  "msg/GraspStatus.msg"
  "msg/Reference.msg"
  "msg/SensorFault.msg"
  "srv/Grasp.srv"
  "action/Grasp.action"
  DEPENDENCIES std_msgs builtin_interfaces action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
