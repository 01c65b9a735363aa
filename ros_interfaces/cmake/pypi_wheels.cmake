# Fix-ups for building ROS 2 interface packages against the ROS 2 Jazzy wheels from PyPI with
# plain cmake (tools/build-msgs passes this file as CMAKE_PROJECT_INCLUDE). A colcon build in
# a ROS 2 install does not use it.
#
# The wheels' exported CMake targets carry include directories of the machine they were built
# on (the manylinux image's /opt/python/cp3XX-cp3XX/include/python3.XX). CMake refuses to
# generate when an imported target names a missing directory, so at the end of the top-level
# CMakeLists.txt every imported target's missing include directory is dropped; the Python
# headers themselves come from the local interpreter (FindPython3's Development.Module).
cmake_minimum_required(VERSION 3.21)  # IMPORTED_TARGETS, cmake_language(DEFER)

function(_pypi_wheels_drop_missing_include_dirs)
  get_property(targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(target IN LISTS targets)
    get_target_property(dirs "${target}" INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT dirs)
      continue()
    endif()
    set(kept "")
    set(dropped FALSE)
    foreach(dir IN LISTS dirs)
      if(dir MATCHES "^\\$<" OR EXISTS "${dir}")
        list(APPEND kept "${dir}")
      else()
        set(dropped TRUE)
      endif()
    endforeach()
    if(dropped)
      set_target_properties("${target}" PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${kept}")
    endif()
  endforeach()
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _pypi_wheels_drop_missing_include_dirs)
