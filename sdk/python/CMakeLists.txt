# The Python extension patterntrack._core: thin pybind11 bindings over the SDK.
find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 CONFIG REQUIRED)

pybind11_add_module(_core
  src/module.cpp
  src/bind_pattern.cpp
  src/bind_camera.cpp
  src/bind_pose.cpp
  src/bind_wire.cpp
)
target_link_libraries(_core PRIVATE pt_core)
foreach(lib pt_pose pt_wire)
  if(TARGET ${lib})
    target_link_libraries(_core PRIVATE ${lib})
  endif()
endforeach()
pt_target_defaults(_core)

install(TARGETS _core LIBRARY DESTINATION patterntrack)
install(FILES ${PT_PATTERNS_DIR}/iphone-lidar.json ${PT_PATTERNS_DIR}/iphone-lidar-published.json
              ${PT_PATTERNS_DIR}/devices.json
        DESTINATION patterntrack/patterns)
