if(TARGET pt_firmware)
  find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
  pt_add_gtest(test_firmware
    SOURCES test_capture_folder.cpp test_detector.cpp test_lifter.cpp
            test_slot_clock.cpp test_links.cpp test_config.cpp test_host_control.cpp
            test_hardware_sources.cpp test_camera_timing.cpp
            test_emission_scene_source.cpp
    LIBS pt_firmware ${OpenCV_LIBS})
  target_compile_definitions(test_firmware PRIVATE
    PT_FIRMWARE_EXAMPLE_CONFIG="${PROJECT_SOURCE_DIR}/firmware/system/patterntrackd.json")
endif()
if(TARGET pt_emitter_sim)
  # Passive emitter lock: stages and closed loop on the timing models.
  pt_add_gtest(test_emitter_lock
    SOURCES test_emitter_timing_models.cpp test_emission_bands.cpp test_control_delay.cpp
            test_passive_lock.cpp test_emitter_lock_daemon.cpp
    LIBS pt_emitter_sim nlohmann_json::nlohmann_json ${OpenCV_LIBS})
endif()
