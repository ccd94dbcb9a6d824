# Module firmware: the pt_firmware library (stages) and the thin patterntrackd main.
#   PT_WITH_LIBCAMERA  camera source (auto: on when libcamera is found)
#   PT_WITH_GPIOD      GPIO trigger for the IMX296 (auto: on when libgpiod 1.x is found)
#   PT_FIRMWARE_STATIC link patterntrackd statically (the aarch64 file/sim build)
#   PT_LIBCAMERA_PREFIX a libcamera installed there (scripts/libcamera.sh) is used
#                      instead of the system's: dynamic, like the Pi's own
option(PT_FIRMWARE_STATIC "Link patterntrackd statically" OFF)
set(PT_WITH_LIBCAMERA AUTO CACHE STRING "Build the libcamera source (ON, OFF, AUTO)")
set(PT_LIBCAMERA_PREFIX "" CACHE PATH "libcamera prefix (scripts/libcamera.sh), searched first")
if(PT_LIBCAMERA_PREFIX)
  set(ENV{PKG_CONFIG_PATH} "${PT_LIBCAMERA_PREFIX}/lib/pkgconfig")
endif()
set(PT_WITH_GPIOD AUTO CACHE STRING "Build the GPIO trigger (ON, OFF, AUTO)")

if(PT_FIRMWARE_STATIC)
  set(CMAKE_FIND_LIBRARY_SUFFIXES .a)  # static archives only (the platform default puts .so first)
endif()
find_package(PkgConfig)
find_package(PNG REQUIRED)

add_library(pt_firmware STATIC
  src/log.cpp
  src/png_io.cpp
  src/detector.cpp
  src/depth_rays.cpp
  src/lifter.cpp
  src/encoder.cpp
  src/config.cpp
  src/slot_clock.cpp
  src/pipeline.cpp
  src/auth_counter.cpp
  src/host_control.cpp
  src/daemon.cpp
  src/links/transports.cpp
  src/links/link.cpp
  src/sources/capture_folder.cpp
  src/sources/file_source.cpp
  src/sources/camera_timing.cpp
  src/sources/control_delay.cpp
  src/sources/emission_scene_source.cpp
)
# The detector's pixel loops are written to auto-vectorise; -O2's cost model does not.
set_source_files_properties(src/detector.cpp PROPERTIES COMPILE_OPTIONS "-O3")
target_include_directories(pt_firmware PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
# Camera and emitter timing models (firmware/sim): the tests' and benchmarks' world,
# and the emissions: source's simulated camera.
add_library(pt_timing_models STATIC sim/emitter_timing_model.cpp sim/camera_timing_model.cpp)
target_include_directories(pt_timing_models PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/sim
                                                   ${CMAKE_CURRENT_SOURCE_DIR}/src)
pt_target_defaults(pt_timing_models)
target_link_libraries(pt_firmware PUBLIC pt_core pt_wire pt_timing_models Eigen3::Eigen
                                  nlohmann_json::nlohmann_json PNG::PNG)
find_package(Threads REQUIRED)
target_link_libraries(pt_firmware PUBLIC Threads::Threads)

if(NOT PT_WITH_LIBCAMERA STREQUAL "OFF" AND PkgConfig_FOUND)
  pkg_check_modules(LIBCAMERA IMPORTED_TARGET libcamera)
endif()
if(LIBCAMERA_FOUND)
  target_sources(pt_firmware PRIVATE src/sources/libcamera_source.cpp)
  target_link_libraries(pt_firmware PUBLIC PkgConfig::LIBCAMERA)
  target_compile_definitions(pt_firmware PUBLIC PT_HAVE_LIBCAMERA)
  message(STATUS "patterntrackd: libcamera ${LIBCAMERA_VERSION} source enabled (${LIBCAMERA_LINK_LIBRARIES})")
elseif(PT_WITH_LIBCAMERA STREQUAL "ON")
  message(FATAL_ERROR "PT_WITH_LIBCAMERA=ON but libcamera was not found")
else()
  message(STATUS "patterntrackd: built without the libcamera source")
endif()

if(NOT PT_WITH_GPIOD STREQUAL "OFF" AND PkgConfig_FOUND)
  pkg_check_modules(GPIOD IMPORTED_TARGET libgpiod<2)
endif()
if(GPIOD_FOUND)
  target_sources(pt_firmware PRIVATE src/gpio_trigger.cpp)
  # Cross builds for the Pi take libgpiod 1.x's archive: the Pi's release may
  # ship libgpiod 2 (another soname and API) while bringing the same libcamera.
  find_library(PT_GPIOD_ARCHIVE NAMES libgpiod.a HINTS ${GPIOD_LIBRARY_DIRS})
  if(CMAKE_CROSSCOMPILING AND PT_GPIOD_ARCHIVE)
    target_include_directories(pt_firmware PUBLIC ${GPIOD_INCLUDE_DIRS})
    target_link_libraries(pt_firmware PUBLIC ${PT_GPIOD_ARCHIVE})
  else()
    target_link_libraries(pt_firmware PUBLIC PkgConfig::GPIOD)
  endif()
  target_compile_definitions(pt_firmware PUBLIC PT_HAVE_GPIOD)
  message(STATUS "patterntrackd: libgpiod ${GPIOD_VERSION} trigger enabled")
elseif(PT_WITH_GPIOD STREQUAL "ON")
  message(FATAL_ERROR "PT_WITH_GPIOD=ON but libgpiod 1.x was not found")
endif()
pt_target_defaults(pt_firmware)

add_executable(patterntrackd src/main.cpp)
target_link_libraries(patterntrackd PRIVATE pt_firmware)
target_compile_definitions(patterntrackd PRIVATE PT_FIRMWARE_VERSION="${PROJECT_VERSION}")
if(PT_FIRMWARE_STATIC)
  target_link_options(patterntrackd PRIVATE -static)
endif()
pt_target_defaults(patterntrackd)
install(TARGETS patterntrackd RUNTIME DESTINATION bin)

if(PT_BUILD_BENCH AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/bench/CMakeLists.txt)
  add_subdirectory(bench)
endif()

# Passive emitter lock (firmware stages, run by patterntrackd with lock.emitters
# "free-running") and the closed loop it is tested against (simulator: tests and
# benchmarks only, not in patterntrackd).
target_sources(pt_firmware PRIVATE src/control_delay_estimator.cpp src/emission_bands.cpp
                                   src/emitter_track.cpp src/emitter_discovery.cpp
                                   src/passive_lock.cpp src/emitter_lock_stage.cpp)
if(PT_BUILD_TESTS OR PT_BUILD_BENCH)
  add_library(pt_emitter_sim STATIC sim/lock_simulation.cpp)
  target_link_libraries(pt_emitter_sim PUBLIC pt_firmware)
  pt_target_defaults(pt_emitter_sim)
endif()
