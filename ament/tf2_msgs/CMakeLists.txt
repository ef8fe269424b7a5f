cmake_minimum_required(VERSION 3.20)
project(tf2_msgs)

# tf2_msgs (ros2/geometry2, Jazzy) has no wheel on the package index: tether-sim builds its
# message type support from the .msg files at set-up time (scripts/build_tf2_msgs.sh).

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)

# The ROS wheels' exported Python targets carry the include paths of the machine that built
# them (/opt/python/...): point them at this interpreter's Python and NumPy headers instead.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
get_directory_property(_imported IMPORTED_TARGETS)
foreach(_t IN LISTS _imported)
  get_target_property(_inc ${_t} INTERFACE_INCLUDE_DIRECTORIES)
  if(_inc)
    set(_fixed "")
    set(_changed FALSE)
    foreach(_d IN LISTS _inc)
      if(EXISTS "${_d}" OR _d MATCHES "^\\$<")
        list(APPEND _fixed "${_d}")
      else()
        set(_changed TRUE)
      endif()
    endforeach()
    if(_changed)
      list(APPEND _fixed ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
      list(REMOVE_DUPLICATES _fixed)
      set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_fixed}")
    endif()
  endif()
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TF2Error.msg"
  "msg/TFMessage.msg"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
