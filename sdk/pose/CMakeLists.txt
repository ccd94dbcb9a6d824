# pt_pose: a peer's projector pose from its dots (P3P/P4P, candidate squares,
# hypothesis scoring, refinement), the tracker, and device models.
add_library(pt_pose
  src/p3p_lambda_twist.cpp
  src/p4p.cpp
  src/pattern_index.cpp
  src/candidate_squares.cpp
  src/hypothesis_scorer.cpp
  src/local_surface.cpp
  src/pose_refiner.cpp
  src/pose_estimator.cpp
  src/pose_options.cpp
  src/tracker.cpp
  src/device_model.cpp
)
add_library(patterntrack::pose ALIAS pt_pose)
target_include_directories(pt_pose PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(pt_pose PUBLIC pt_core Eigen3::Eigen PRIVATE nlohmann_json::nlohmann_json)
pt_target_defaults(pt_pose)

if(PT_BUILD_BENCH)
  add_executable(pt_pose_bench bench/pose_bench.cpp)
  target_link_libraries(pt_pose_bench PRIVATE pt_pose)
  target_compile_definitions(pt_pose_bench PRIVATE PT_PATTERNS_DIR_DEFAULT="${PT_PATTERNS_DIR}")
  pt_target_defaults(pt_pose_bench)
  add_executable(pt_phase_bench bench/phase_bench.cpp)
  target_link_libraries(pt_phase_bench PRIVATE pt_pose)
  target_compile_definitions(pt_phase_bench PRIVATE PT_PATTERNS_DIR_DEFAULT="${PT_PATTERNS_DIR}")
  pt_target_defaults(pt_phase_bench)
endif()
