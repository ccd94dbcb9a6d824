find_package(OpenCV REQUIRED COMPONENTS core calib3d)  # reference projection of the camera model
pt_add_gtest(test_core SOURCES test_pattern_model.cpp test_camera_model.cpp
  LIBS pt_core nlohmann_json::nlohmann_json ${OpenCV_LIBS})
