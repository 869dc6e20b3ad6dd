find_package(GTest REQUIRED)
include(GoogleTest)

add_executable(mipcast_tests
  test_geometry.cpp
  test_reference.cpp
  test_readers.cpp
  test_incomplete_inputs.cpp
  test_dicom_syntaxes.cpp
  test_load_part.cpp
  test_datasets.cpp
  test_cli.cpp
  test_movie.cpp
  test_engine.cpp
  test_paths.cpp
  test_kernels.cpp
  test_modes.cpp
  test_trilinear.cpp
  test_brickfile.cpp
  test_compare.cpp
  test_fuzz_inputs.cpp
  test_window.cpp
  test_api.cpp
  test_serve.cpp
  test_file_changes.cpp
  test_mpi.cpp
  test_vrt.cpp
  test_depth.cpp
  test_enhanced.cpp
)
target_include_directories(mipcast_tests PRIVATE ${CMAKE_SOURCE_DIR}/src)
mipcast_use_itk(mipcast_tests PRIVATE)
# The DICOM syntax tests write files with GDCM's API and convert them with its gdcmconv (libgdcm-tools); without
# gdcmconv they skip.
target_include_directories(mipcast_tests SYSTEM PRIVATE ${GDCM_INCLUDE_DIRS})
find_program(MIPCAST_GDCMCONV gdcmconv)
if(NOT MIPCAST_GDCMCONV)
  message(STATUS "DicomSyntaxes, DicomMultiframe: will be skipped: gdcmconv not found (scripts/install-deps.sh)")
endif()
pkg_check_modules(WEBPDEMUX REQUIRED IMPORTED_TARGET libwebpdemux)  # decodes the animated WebP movies
target_link_libraries(mipcast_tests PRIVATE mipcast_fuzz_input GTest::gtest_main PkgConfig::WEBPDEMUX PkgConfig::HTTPLIB Boost::headers
                                            PkgConfig::XXHASH gdcmMSFF ZLIB::ZLIB
                                            PkgConfig::CAIRO nlohmann_json::nlohmann_json)
target_compile_definitions(mipcast_tests PRIVATE
  MIPCAST_DATASETS="${CMAKE_SOURCE_DIR}/../shared/datasets"
  MIPCAST_EXE="$<TARGET_FILE:mipcast>"
  MIPCAST_GDCMCONV="${MIPCAST_GDCMCONV}"
  MIPCAST_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
if(MPI_C_FOUND)
  target_compile_definitions(mipcast_tests PRIVATE MIPCAST_MPIRUN="${MPIEXEC_EXECUTABLE}")
endif()
add_dependencies(mipcast_tests mipcast)
gtest_discover_tests(mipcast_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)

# cmake --install and find_package(mipcast) from a separate project (the examples); not in the sanitizer builds,
# whose libraries a plain consumer cannot load.
if(NOT CMAKE_CXX_FLAGS MATCHES "-fsanitize")
  add_test(NAME Install.FindPackageBuildsTheExamples
           COMMAND bash ${CMAKE_SOURCE_DIR}/tests/install_test.sh ${CMAKE_BINARY_DIR} ${CMAKE_SOURCE_DIR})
  set_tests_properties(Install.FindPackageBuildsTheExamples PROPERTIES TIMEOUT 600)
endif()

# The viewer page in headless Chromium against `mipcast serve` (tests/browser/run.sh: npm ci of puppeteer-core on
# first run). Without node or Debian's chromium the script exits 77 and ctest reports the test as skipped.
find_program(MIPCAST_NODE node)
if(NOT MIPCAST_NODE OR NOT EXISTS /usr/bin/chromium)
  message(STATUS "Browser.Viewer: will be skipped: node or /usr/bin/chromium not found (scripts/install-deps.sh)")
endif()
add_test(NAME Browser.Viewer COMMAND bash ${CMAKE_SOURCE_DIR}/tests/browser/run.sh)
set_tests_properties(Browser.Viewer PROPERTIES TIMEOUT 600 SKIP_RETURN_CODE 77 RUN_SERIAL TRUE
  ENVIRONMENT "MIPCAST_EXE=$<TARGET_FILE:mipcast>;MIPCAST_BROWSER_OUT=${CMAKE_BINARY_DIR}/browser")

# The Python module's tests (tests/python, pytest), against the `mipcast` command.
if(TARGET mipcast_python)
  execute_process(COMMAND ${MIPCAST_PYTHON} -c "import pytest" RESULT_VARIABLE no_pytest OUTPUT_QUIET ERROR_QUIET)
  if(no_pytest)
    message(STATUS "Python tests: not registered (no pytest for ${MIPCAST_PYTHON}: python3-pytest)")
  else()
    add_test(NAME Python COMMAND ${MIPCAST_PYTHON} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/python)
    set_tests_properties(Python PROPERTIES TIMEOUT 600 ENVIRONMENT
      "PYTHONPATH=$<TARGET_FILE_DIR:mipcast_python>;MIPCAST_EXE=$<TARGET_FILE:mipcast>;MIPCAST_DATASETS=${CMAKE_SOURCE_DIR}/../shared/datasets")
  endif()
else()
  message(STATUS "Python tests: not registered (the module is not built)")
endif()
