cmake_minimum_required(VERSION 3.18)

# Version comes from pyproject.toml when built by scikit-build-core.
if(NOT DEFINED SKBUILD_PROJECT_NAME)
  set(SKBUILD_PROJECT_NAME swarmfly)
  set(SKBUILD_PROJECT_VERSION 0.1.0)
endif()
project(${SKBUILD_PROJECT_NAME} VERSION ${SKBUILD_PROJECT_VERSION} LANGUAGES CXX)

option(SWARMFLY_BUILD_PYTHON "Build the pybind11 module swarmfly._core" ON)
option(SWARMFLY_BUILD_TESTS "Build the C++ tests (GoogleTest, run by ctest)" OFF)
option(SWARMFLY_BUILD_BENCHMARKS "Build the C++ benchmarks (Google Benchmark)" OFF)
option(SWARMFLY_WERROR "Treat compiler warnings as errors" OFF)
option(SWARMFLY_SANITIZE "Build with AddressSanitizer and UBSan" OFF)

# A default build type only when none is given.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)

include(SwarmflyDependencies)

# ---- the core: a static, position-independent library without Python ----
file(GLOB SWARMFLY_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/src/*.cpp)
add_library(swarmfly_core STATIC ${SWARMFLY_CORE_SOURCES})
add_library(swarmfly::core ALIAS swarmfly_core)
target_include_directories(swarmfly_core PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/cpp/include>)
target_link_libraries(swarmfly_core PUBLIC Eigen3::Eigen Ceres::ceres)
target_compile_features(swarmfly_core PUBLIC cxx_std_17)

set(SWARMFLY_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)
if(SWARMFLY_WERROR)
  list(APPEND SWARMFLY_WARNINGS -Werror)
endif()
target_compile_options(swarmfly_core PRIVATE ${SWARMFLY_WARNINGS})
if(SWARMFLY_SANITIZE)
  target_compile_options(swarmfly_core PUBLIC -fsanitize=address,undefined,float-cast-overflow -fno-omit-frame-pointer)
  target_link_options(swarmfly_core PUBLIC -fsanitize=address,undefined,float-cast-overflow)
endif()

# ---- Python module ----
if(SWARMFLY_BUILD_PYTHON)
  find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  file(GLOB SWARMFLY_BINDING_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bindings/*.cpp)
  python_add_library(_core MODULE ${SWARMFLY_BINDING_SOURCES} WITH_SOABI)
  target_link_libraries(_core PRIVATE swarmfly::core pybind11::headers)
  target_compile_definitions(_core PRIVATE SWARMFLY_VERSION_INFO=${PROJECT_VERSION})
  target_compile_options(_core PRIVATE ${SWARMFLY_WARNINGS})
  install(TARGETS _core DESTINATION swarmfly)
endif()

# ---- C++ tests ----
if(SWARMFLY_BUILD_TESTS)
  enable_testing()
  find_package(GTest)
  if(NOT GTest_FOUND)
    message(FATAL_ERROR "GoogleTest not found: install it with `apt-get install libgtest-dev`")
  endif()
  include(GoogleTest)
  file(GLOB SWARMFLY_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/cpp/*.cpp)
  add_executable(swarmfly_tests ${SWARMFLY_TEST_SOURCES})
  target_link_libraries(swarmfly_tests PRIVATE swarmfly::core GTest::gtest GTest::gtest_main)
  target_compile_options(swarmfly_tests PRIVATE ${SWARMFLY_WARNINGS})
  gtest_discover_tests(swarmfly_tests DISCOVERY_TIMEOUT 60)
endif()

# ---- C++ benchmarks ----
if(SWARMFLY_BUILD_BENCHMARKS)
  find_package(benchmark)
  if(NOT benchmark_FOUND)
    message(FATAL_ERROR "Google Benchmark not found: install it with `apt-get install libbenchmark-dev`")
  endif()
  file(GLOB SWARMFLY_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/benchmarks/cpp/*.cpp)
  foreach(src ${SWARMFLY_BENCH_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE swarmfly::core benchmark::benchmark)
  endforeach()
endif()
