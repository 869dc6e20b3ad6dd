# Fuzz inputs, seeds and (with MIPCAST_BUILD_FUZZERS, clang only) one libFuzzer target per input path.
add_library(mipcast_samples STATIC ${CMAKE_SOURCE_DIR}/tests/sample_files.cpp)
mipcast_use_itk(mipcast_samples PUBLIC)
target_link_libraries(mipcast_samples PUBLIC ${ITK_LIBRARIES})

add_library(mipcast_fuzz_input STATIC fuzz_input.cpp seeds.cpp)
target_include_directories(mipcast_fuzz_input PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(mipcast_fuzz_input PUBLIC mipcast_cli mipcast_samples)
# The seeds take DICOM headers from the shared datasets when they are there (MIPCAST_DATASETS overrides).
target_compile_definitions(mipcast_fuzz_input PRIVATE MIPCAST_DATASETS="${CMAKE_SOURCE_DIR}/../shared/datasets")

add_executable(mipcast_fuzz_seeds seeds_main.cpp)
target_link_libraries(mipcast_fuzz_seeds PRIVATE mipcast_fuzz_input)

if(MIPCAST_BUILD_FUZZERS)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "MIPCAST_BUILD_FUZZERS needs clang (use the fuzz preset)")
  endif()
  set(kinds Dicom:dicom DicomSeries:dicom_series DicomNative:dicom_native Nifti:nifti Nrrd:nrrd MetaImage:metaimage Raw:raw Brick:brick Cli:cli Request:request Tf:tf)
  foreach(k ${kinds})
    string(REPLACE ":" ";" kv ${k})
    list(GET kv 0 enum)
    list(GET kv 1 name)
    add_executable(fuzz_${name} fuzz_target.cpp)
    target_compile_definitions(fuzz_${name} PRIVATE MIPCAST_FUZZ_KIND=mipcast::fuzz::Kind::${enum})
    target_link_libraries(fuzz_${name} PRIVATE mipcast_fuzz_input)
    target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  endforeach()
endif()
