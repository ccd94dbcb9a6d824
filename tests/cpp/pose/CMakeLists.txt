# Pose tests. OpenCV is a test-only dependency (independent P3P/PnP cross-check).
find_package(OpenCV REQUIRED COMPONENTS core calib3d)
pt_add_gtest(test_pose_p3p SOURCES test_p3p.cpp LIBS pt_pose ${OpenCV_LIBS})
target_include_directories(test_pose_p3p SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
pt_add_gtest(test_pose_estimator SOURCES test_estimator.cpp LIBS pt_pose)
target_include_directories(test_pose_estimator PRIVATE ${PROJECT_SOURCE_DIR}/sdk/pose/bench)
pt_add_gtest(test_pose_tracker SOURCES test_tracker.cpp LIBS pt_pose)
target_include_directories(test_pose_tracker PRIVATE ${PROJECT_SOURCE_DIR}/sdk/pose/bench)
pt_add_gtest(test_pose_pattern_index SOURCES test_pattern_index.cpp LIBS pt_pose)
