# SPDX-License-Identifier: Apache-2.0
cmake_minimum_required(VERSION 3.8)
project(fcev_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

set(msg_files
  "msg/Site1Coupling.msg"
  "msg/Site2Coupling.msg"
  "msg/FuelCellState.msg"
  "msg/FuelCellCommand.msg"
  "msg/BatteryPower.msg"
  "msg/BatteryCommand.msg"
  "msg/DriverState.msg"
  "msg/MotorState.msg"
  "msg/MotorCommand.msg"
  "msg/MotorMeasurement.msg"
  "msg/RoadLoadCommand.msg"
  "msg/VehicleState.msg"
  "msg/LinkStatistics.msg"
  "msg/ObserverStatus.msg"
  "msg/StepDone.msg"
  "msg/IndicatorRow.msg"
  "msg/EnergyRow.msg"
  "msg/AnalysisSummary.msg"
)
set(srv_files
  "srv/Analyze.srv"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  ${srv_files}
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
