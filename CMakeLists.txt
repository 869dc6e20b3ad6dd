cmake_minimum_required(VERSION 3.25)
project(mipcast VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(MIPCAST_BUILD_TESTS "Build the tests" ON)
option(MIPCAST_BUILD_BENCH "Build the benchmarks" ON)
option(MIPCAST_BUILD_FUZZERS "Build the libFuzzer targets (clang; see the fuzz preset)" OFF)

# Bit-exact results across engines and SIMD targets: no contraction into fused multiply-add.
add_compile_options(-Wall -Wextra -Wpedantic -ffp-contract=off)

find_package(ITK 5 REQUIRED COMPONENTS ITKIOGDCM ITKIONIFTI ITKIONRRD ITKIOMeta ITKIOImageBase)
find_package(TBB REQUIRED)
find_package(hwy REQUIRED)
find_package(PNG REQUIRED)
find_package(ZLIB REQUIRED)  # gzip NIfTI voxels, decompressed in one stream
find_package(GDCM REQUIRED)  # ITK's DICOM IO is built on it; used directly for warnings, syntaxes and frames
# Targets that include ITK headers call this (clang needs cmake/clang-itk/itk_clang_prelude.h).
function(mipcast_use_itk target scope)
  target_include_directories(${target} SYSTEM ${scope} ${ITK_INCLUDE_DIRS})
  if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    target_compile_options(${target} ${scope} -include ${CMAKE_SOURCE_DIR}/cmake/clang-itk/itk_clang_prelude.h
                                               -Wno-builtin-macro-redefined)
  endif()
endfunction()
find_package(CLI11 CONFIG QUIET)
# Movie outputs: FFmpeg (MP4, WebM), giflib (GIF), libwebp's animation encoder (WebP).
find_package(PkgConfig REQUIRED)
pkg_check_modules(FFMPEG REQUIRED IMPORTED_TARGET libavformat libavcodec libavutil)
pkg_check_modules(WEBP REQUIRED IMPORTED_TARGET libwebp libwebpmux)
find_package(GIF REQUIRED)

# The libraries are shared, so that a consumer (or the Python module) needs none of their private dependencies
# at build time: mipcast_core (volumes, rendering, windows, image encoding; no ITK) and mipcast_io (loading files
# through ITK, movies through FFmpeg, giflib and libwebp).
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
include(GNUInstallDirs)
set(CMAKE_INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
add_library(mipcast_core SHARED
  src/volume/volume.cpp
  src/volume/buffer.cpp
  src/volume/convert.cpp
  src/volume/phantom.cpp
  src/render/geometry.cpp
  src/render/projection.cpp
  src/render/reference.cpp
  src/render/engine.cpp
  src/render/paths.cpp
  src/render/view_queries.cpp
  src/render/schedule.cpp
  src/render/bricks.cpp
  src/util/mapping_watch.cpp
  src/render/renderer.cpp
  src/render/brickfile.cpp
  src/render/kernel.cpp
  src/render/vrt.cpp
  src/render/vrt_engine.cpp
  src/render/depth.cpp
  src/render/depth_engine.cpp
  src/render/enhanced.cpp
  src/render/enhanced_engine.cpp
  src/render/subcells.cpp
  src/render/simd.cpp
  src/image/window.cpp
  src/image/writers.cpp
)
target_include_directories(mipcast_core PUBLIC $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}/include>
                                               $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
                                        PRIVATE ${CMAKE_SOURCE_DIR})
pkg_check_modules(XXHASH REQUIRED IMPORTED_TARGET libxxhash)
find_package(nlohmann_json 3 REQUIRED)  # transfer functions (header-only; also the CLI's compare reports)
target_link_libraries(mipcast_core PRIVATE TBB::tbb hwy::hwy PNG::PNG PkgConfig::XXHASH
                                           $<BUILD_INTERFACE:nlohmann_json::nlohmann_json>)
set_target_properties(mipcast_core PROPERTIES EXPORT_NAME core VERSION ${PROJECT_VERSION} SOVERSION 0)

add_library(mipcast_io SHARED
  src/io/load.cpp
  src/io/isolate.cpp
  src/io/header_checks.cpp
  src/io/dicom.cpp
  src/io/raw_reader.cpp
  src/io/streams.cpp
  src/io/dicom_native.cpp
  src/io/itk_module.cpp
  src/io/movie.cpp
  src/io/module.cpp
  src/io/brick_stream.cpp
  src/io/open.cpp
)
# mipcast_io itself uses only ITK's light base libraries (component types, vnl); GDCM, the ITK IO modules and the
# movie libraries are in its modules, loaded on first use (src/io/module.hpp), beside it in the build tree and when
# installed.
mipcast_use_itk(mipcast_io PRIVATE)
target_link_libraries(mipcast_io PUBLIC mipcast_core PRIVATE ITKIOImageBase ITKCommon itkvnl ZLIB::ZLIB ${CMAKE_DL_LIBS})
if(NOT CMAKE_CXX_FLAGS MATCHES "-fsanitize")  # clang's sanitizer runtimes come with the executable
  target_link_options(mipcast_io PRIVATE -Wl,--no-undefined)
endif()
target_compile_definitions(mipcast_io PRIVATE MIPCAST_VERSION="${PROJECT_VERSION}")
set_target_properties(mipcast_io PROPERTIES EXPORT_NAME io VERSION ${PROJECT_VERSION} SOVERSION 0)
add_library(mipcast_itk MODULE src/io/itk_readers.cpp src/io/dicom_gdcm.cpp)
mipcast_use_itk(mipcast_itk PRIVATE)
target_include_directories(mipcast_itk SYSTEM PRIVATE ${GDCM_INCLUDE_DIRS})
target_link_libraries(mipcast_itk PRIVATE mipcast_io mipcast_core ${ITK_LIBRARIES} gdcmMSFF gdcmCommon ZLIB::ZLIB)
target_compile_definitions(mipcast_itk PRIVATE MIPCAST_VERSION="${PROJECT_VERSION}")

add_library(mipcast_movie MODULE src/io/movie_codecs.cpp)
target_link_libraries(mipcast_movie PRIVATE mipcast_core PkgConfig::FFMPEG PkgConfig::WEBP GIF::GIF)
target_compile_definitions(mipcast_movie PRIVATE MIPCAST_VERSION="${PROJECT_VERSION}")

# Hidden symbols but those the headers export (include/mipcast/export.hpp).
set_target_properties(mipcast_core mipcast_io mipcast_itk mipcast_movie PROPERTIES CXX_VISIBILITY_PRESET hidden)
add_library(mipcast::core ALIAS mipcast_core)
add_library(mipcast::io ALIAS mipcast_io)

# mipcast serve: cpp-httplib (HTTP server), Boost.Beast (header-only; WebSocket frames), libjpeg-turbo (quick
# frames while the view moves); the page's files (web/) are embedded into the binary.
find_package(Boost 1.74 REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
pkg_check_modules(TURBOJPEG REQUIRED IMPORTED_TARGET libturbojpeg)
set(MIPCAST_WEB ${CMAKE_SOURCE_DIR}/web/index.html ${CMAKE_SOURCE_DIR}/web/viewer.js ${CMAKE_SOURCE_DIR}/web/viewer.css)
add_custom_command(OUTPUT ${CMAKE_BINARY_DIR}/web_assets.cpp
                   COMMAND ${CMAKE_COMMAND} -DSRC=${CMAKE_SOURCE_DIR} -DOUT=${CMAKE_BINARY_DIR}/web_assets.cpp
                           -P ${CMAKE_SOURCE_DIR}/cmake/embed_web.cmake
                   DEPENDS ${MIPCAST_WEB} ${CMAKE_SOURCE_DIR}/cmake/embed_web.cmake
                   COMMENT "Embedding the viewer page")
# --mpi (docs/distributed.md): with Open MPI when it is installed (scripts/install-deps.sh installs it).
find_package(MPI COMPONENTS C QUIET)
if(MPI_C_FOUND)
  set(MIPCAST_MPI_SOURCE src/cli/mpi.cpp)
else()
  set(MIPCAST_MPI_SOURCE src/cli/mpi_none.cpp)
  message(STATUS "MPI not found: mipcast --mpi is refused (install libopenmpi-dev)")
endif()
# mipcast compare draws its report with cairo and writes its JSON with nlohmann/json.
pkg_check_modules(CAIRO REQUIRED IMPORTED_TARGET cairo)
add_library(mipcast_cli STATIC src/cli/cli.cpp src/cli/commands.cpp src/cli/compare.cpp src/cli/modes.cpp src/cli/open.cpp
                               src/cli/options.cpp src/cli/progress.cpp src/cli/serve.cpp src/cli/ws.cpp
                               ${MIPCAST_MPI_SOURCE} ${CMAKE_BINARY_DIR}/web_assets.cpp)
# The front ends and mipcast_io see mipcast_core through its public headers only: no include path reaches src/.
target_include_directories(mipcast_cli PRIVATE ${CMAKE_SOURCE_DIR}/src/cli)
target_link_libraries(mipcast_cli PUBLIC mipcast_io TBB::tbb PRIVATE PkgConfig::HTTPLIB Boost::headers PkgConfig::TURBOJPEG
                                                                   PkgConfig::CAIRO nlohmann_json::nlohmann_json)
if(TARGET CLI11::CLI11)
  target_link_libraries(mipcast_cli PRIVATE CLI11::CLI11)
endif()
if(MPI_C_FOUND)
  target_link_libraries(mipcast_cli PRIVATE MPI::MPI_C)
endif()
add_executable(mipcast src/cli/main.cpp)
target_link_libraries(mipcast PRIVATE mipcast_cli)
add_dependencies(mipcast mipcast_itk mipcast_movie)

option(MIPCAST_BUILD_EXAMPLES "Build the examples of docs/api.md" ON)
if(MIPCAST_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()

# cmake --install: the command, the libraries, the public headers and a package for find_package(mipcast).
include(CMakePackageConfigHelpers)
install(TARGETS mipcast RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS mipcast_core mipcast_io EXPORT mipcastTargets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS mipcast_movie mipcast_itk LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/mipcast DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
set(MIPCAST_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/mipcast)
install(EXPORT mipcastTargets NAMESPACE mipcast:: DESTINATION ${MIPCAST_CMAKE_DIR})
configure_package_config_file(cmake/mipcastConfig.cmake.in ${CMAKE_BINARY_DIR}/mipcastConfig.cmake
                              INSTALL_DESTINATION ${MIPCAST_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_BINARY_DIR}/mipcastConfigVersion.cmake COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_BINARY_DIR}/mipcastConfig.cmake ${CMAKE_BINARY_DIR}/mipcastConfigVersion.cmake
        DESTINATION ${MIPCAST_CMAKE_DIR})

if(MIPCAST_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_executable(mipcast_kernel_bench bench/kernels.cpp)
  target_include_directories(mipcast_kernel_bench PRIVATE ${CMAKE_SOURCE_DIR})
  target_link_libraries(mipcast_kernel_bench PRIVATE mipcast_core TBB::tbb benchmark::benchmark)
  add_executable(mipcast_renderer_bench bench/renderer_api.cpp)
  target_link_libraries(mipcast_renderer_bench PRIVATE mipcast_core benchmark::benchmark)
endif()

option(MIPCAST_BUILD_PYTHON "Build the Python module when pybind11 and NumPy are found (python/)" ON)
if(MIPCAST_BUILD_PYTHON)
  add_subdirectory(python)
endif()

if(MIPCAST_BUILD_TESTS OR MIPCAST_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()

if(MIPCAST_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
