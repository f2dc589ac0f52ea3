cmake_minimum_required(VERSION 3.8)
project(ppsr_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

# Work-around for the ROS 2 PyPI wheels only: their imported targets (for example
# std_msgs::std_msgs__rosidl_generator_py) carry the include directory of the wheel builder,
# /opt/python/cpXY-cpXY/include/pythonX.Y, which does not exist here, and CMake stops at generate.
# On a real ROS install no target has such a path, so this loop changes nothing there.
function(ppsr_msgs_drop_wheel_build_includes dir)
  get_property(targets DIRECTORY "${dir}" PROPERTY IMPORTED_TARGETS)
  foreach(target IN LISTS targets)
    get_target_property(includes ${target} INTERFACE_INCLUDE_DIRECTORIES)
    if(includes)
      set(kept "")
      foreach(inc IN LISTS includes)
        if(inc MATCHES "^/opt/python/" AND NOT EXISTS "${inc}")
          continue()
        endif()
        list(APPEND kept "${inc}")
      endforeach()
      set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${kept}")
    endif()
  endforeach()
endfunction()
ppsr_msgs_drop_wheel_build_includes("${CMAKE_CURRENT_SOURCE_DIR}")

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Action.msg"
  "msg/Belief.msg"
  "msg/GroundTruth.msg"
  "msg/TactilePressures.msg"
  "srv/Reset.srv"
  DEPENDENCIES std_msgs
)

# The generated Python extension links against imported targets found during generation too.
ppsr_msgs_drop_wheel_build_includes("${CMAKE_CURRENT_SOURCE_DIR}")

ament_export_dependencies(rosidl_default_runtime)
ament_package()
