# The Python module `mipcast` (docs/python.md): built into ${CMAKE_BINARY_DIR}/python when pybind11 and NumPy
# are found for Python_EXECUTABLE (default /usr/bin/python3: Debian's, which has python3-pybind11 and NumPy).
if(CMAKE_CXX_FLAGS MATCHES "-fsanitize")
  message(STATUS "Python module: not built in a sanitizer build (python3 would need the runtime preloaded)")
  return()
endif()
if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "The Python the module is built for")
endif()
find_package(Python 3 COMPONENTS Interpreter Development.Module NumPy QUIET)
if(Python_FOUND AND Python_NumPy_FOUND)
  set(PYBIND11_FINDPYTHON ON)
  find_package(pybind11 CONFIG QUIET)
endif()
if(NOT pybind11_FOUND)
  message(STATUS "Python module: not built (needs pybind11 and NumPy for ${Python_EXECUTABLE}: "
                 "pybind11-dev python3-pybind11 python3-numpy)")
  return()
endif()
set(MIPCAST_PYTHON ${Python_EXECUTABLE} CACHE INTERNAL "The Python the module is built for (tests/)")
message(STATUS "Python module: mipcast for ${Python_EXECUTABLE} (Python ${Python_VERSION}) in ${CMAKE_BINARY_DIR}/python")

include(GNUInstallDirs)
pybind11_add_module(mipcast_python MODULE NO_EXTRAS mipcast.cpp)  # no LTO: the work is in the libraries
target_link_libraries(mipcast_python PRIVATE mipcast_io)
target_compile_definitions(mipcast_python PRIVATE MIPCAST_VERSION="${PROJECT_VERSION}")
set(MIPCAST_PYTHON_INSTALL_DIR "lib/python${Python_VERSION_MAJOR}.${Python_VERSION_MINOR}/dist-packages"
    CACHE STRING "Where `cmake --install` puts the Python module, under the prefix")
file(RELATIVE_PATH libdir_from_module "/${MIPCAST_PYTHON_INSTALL_DIR}" "/${CMAKE_INSTALL_LIBDIR}")
set_target_properties(mipcast_python PROPERTIES
  OUTPUT_NAME mipcast
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python
  INSTALL_RPATH "$ORIGIN/${libdir_from_module}")
install(TARGETS mipcast_python LIBRARY DESTINATION ${MIPCAST_PYTHON_INSTALL_DIR})
