# Detector benchmark: our detector and the OpenCV reference (CLAHE clip 5,
# 40x40 px tiles + threshold + connectedComponentsWithStats) on a capture folder.
# Driven by run_detector_bench.py, which renders the frames and scores them.
find_package(OpenCV QUIET COMPONENTS core imgproc)
add_executable(pt_detector_bench detector_bench.cpp)
target_link_libraries(pt_detector_bench PRIVATE pt_firmware)
if(OpenCV_FOUND)
  target_link_libraries(pt_detector_bench PRIVATE ${OpenCV_LIBS})
  target_compile_definitions(pt_detector_bench PRIVATE PT_HAVE_OPENCV)
endif()
pt_target_defaults(pt_detector_bench)

# Passive emitter lock on the camera and emitter timing models (simulator figures).
add_executable(pt_emitter_lock_bench emitter_lock_bench.cpp)
target_link_libraries(pt_emitter_lock_bench PRIVATE pt_emitter_sim)
pt_target_defaults(pt_emitter_lock_bench)
