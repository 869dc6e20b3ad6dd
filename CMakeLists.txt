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

# Bit-exact results across engines and SIMD targets: no contraction into fused multiply-add.
add_compile_options(-Wall -Wextra -Wpedantic -ffp-contract=off)

find_package(ITK 5 REQUIRED COMPONENTS ITKIOGDCM ITKIONIFTI ITKIONRRD ITKIOMeta ITKIOImageBase)
find_package(TBB REQUIRED)
find_package(hwy REQUIRED)
find_package(PNG REQUIRED)
find_package(CLI11 CONFIG QUIET)

add_library(mipcast_core
  src/volume/volume.cpp
  src/volume/phantom.cpp
  src/render/geometry.cpp
  src/render/reference.cpp
  src/render/engine.cpp
  src/render/kernel.cpp
  src/render/simd.cpp
)
target_include_directories(mipcast_core PUBLIC include PRIVATE ${CMAKE_SOURCE_DIR})
target_link_libraries(mipcast_core PUBLIC TBB::tbb hwy::hwy)

add_library(mipcast_io
  src/io/convert.cpp
  src/io/load.cpp
  src/io/raw_reader.cpp
  src/io/itk_readers.cpp
  src/io/writers.cpp
)
target_include_directories(mipcast_io SYSTEM PRIVATE ${ITK_INCLUDE_DIRS})
target_link_libraries(mipcast_io PUBLIC mipcast_core PRIVATE ${ITK_LIBRARIES} PNG::PNG)

add_executable(mipcast src/cli/main.cpp src/cli/commands.cpp)
target_link_libraries(mipcast PRIVATE mipcast_io)
if(TARGET CLI11::CLI11)
  target_link_libraries(mipcast PRIVATE CLI11::CLI11)
endif()

if(MIPCAST_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
