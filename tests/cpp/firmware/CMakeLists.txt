if(TARGET pt_firmware)
  find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
  pt_add_gtest(test_firmware
    SOURCES test_capture_folder.cpp test_detector.cpp test_lifter.cpp
            test_slot_clock.cpp test_links.cpp test_config.cpp test_host_control.cpp
            test_hardware_sources.cpp test_camera_timing.cpp
    LIBS pt_firmware ${OpenCV_LIBS})
  target_compile_definitions(test_firmware PRIVATE
    PT_FIRMWARE_EXAMPLE_CONFIG="${PROJECT_SOURCE_DIR}/firmware/system/patterntrackd.json")
endif()
